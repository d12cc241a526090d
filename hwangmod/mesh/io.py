"""Mesh files as scanners write them: tolerant reading of PLY/OBJ/STL (trimesh) into a MeshData.

BOP model PLYs (writing, strict toolkit-style reading) are hwangmod/bop/ply.py's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.bop.ply import MeshData
from hwangmod.core.errors import MeshError

SUPPORTED = (".ply", ".obj", ".stl")


def load_mesh(path) -> MeshData:
    """Read a PLY (ASCII/binary, n-gons, colours, UV textures), OBJ or STL; raise MeshError on bad input.

    N-gons are triangulated by trimesh; a UV texture is transferred to vertex colours.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise MeshError("file not found", path)
    if path.suffix.lower() not in SUPPORTED:
        raise MeshError(f"unknown mesh format '{path.suffix}' (supported: {', '.join(SUPPORTED)})", path)
    if path.stat().st_size == 0:
        raise MeshError("file is empty", path)
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise MeshError(f"cannot read mesh ({type(exc).__name__}: {str(exc)[:120]})", path) from None
    if not isinstance(m, trimesh.Trimesh) or len(getattr(m, "faces", [])) == 0:
        raise MeshError("no faces (a point cloud is not a mesh)", path)
    v = np.asarray(m.vertices, np.float64)
    f = np.asarray(m.faces, np.int64)
    if v.size == 0:
        raise MeshError("no vertices", path)
    if not np.all(np.isfinite(v)):
        raise MeshError(f"{int((~np.isfinite(v)).any(axis=1).sum())} vertices are NaN or infinite", path)
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError("face indices out of range (truncated file?)", path)
    colors = None
    try:
        vis = m.visual
        if vis.kind == "texture":
            vis = vis.to_color()
        if vis.kind == "vertex":
            colors = np.asarray(vis.vertex_colors)[:, :3].astype(np.uint8)
        elif vis.kind == "face":
            colors = np.asarray(vis.face_colors_to_vertex_colors() if hasattr(vis, "face_colors_to_vertex_colors")
                                else vis.vertex_colors)[:, :3].astype(np.uint8)
    except Exception:  # colour is optional: a broken texture must not stop geometry
        colors = None
    return MeshData(v, f, colors)
