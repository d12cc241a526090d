"""Raw scan -> clean BOP model: clean (pymeshlab), triangulate, centre, align, mm, simplify, colour.

Frames and units: output vertices in millimetres, origin at the centre of the 3D bounding box, the
shortest principal axis (a citrus fruit's stem axis) along +Z. Nothing is written unless every step worked.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.bop.jsonio import load_models_info, save_models_info
from hwangmod.bop.layout import MODELS, MODELS_EVAL, MODELS_INFO, DatasetLayout, model_name
from hwangmod.bop.ply import MeshData, vertex_normals, write_bop_ply
from hwangmod.core.errors import MeshError
from hwangmod.mesh.info import model_info
from hwangmod.mesh.io import load_mesh

# Plausible fruit size (largest bounding-box extent) in mm for unit auto-detection.
FRUIT_MM = (20.0, 250.0)
UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
# Floating fragments: connected components whose bounding-box diagonal is below this % of the mesh's.
FRAGMENT_PERCENT = 20


@dataclass(frozen=True)
class PrepareReport:
    """What ``prepare`` did to one scan, built once every step has worked. Counts are of the triangulated
    mesh (before: as read; after: the written model); ``diameter_mm`` is the written model's (mm)."""

    input: str
    faces_before: int
    vertices_before: int
    faces_after: int
    vertices_after: int
    components_removed: int
    holes_before: int
    holes_closed: int
    watertight: bool
    units: str
    units_auto: bool
    scale_to_mm: float
    diameter_mm: float
    outputs: list[str]

    def lines(self) -> list[str]:
        return [
            f"input       {self.input}",
            f"faces       {self.faces_before} -> {self.faces_after}",
            f"vertices    {self.vertices_before} -> {self.vertices_after}",
            f"components  {self.components_removed} floating removed",
            f"holes       {self.holes_closed} of {self.holes_before} closed",
            f"watertight  {'yes' if self.watertight else 'no'}",
            f"units       {self.units} ({'auto-detected' if self.units_auto else 'given'}), x{self.scale_to_mm:g} to mm",
            f"diameter    {self.diameter_mm:.2f} mm",
        ] + [f"wrote       {p}" for p in self.outputs]

    def as_dict(self) -> dict:
        return asdict(self)


def detect_units(extent: float, path=None) -> str:
    for unit, k in (("mm", 1.0), ("cm", 10.0), ("m", 1000.0)):
        if FRUIT_MM[0] <= extent * k <= FRUIT_MM[1]:
            return unit
    raise MeshError(
        f"cannot detect units: largest extent {extent:g} is no plausible fruit size in m, cm or mm; use --units", path
    )


def _ml():
    import pymeshlab

    return pymeshlab


def _pure(ml, x):
    return (getattr(ml, "PureValue", None) or ml.AbsoluteValue)(float(x))


def n_components(faces: np.ndarray, n_vertices: int) -> int:
    """Connected components of the mesh (over faces; unreferenced vertices do not count)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces)
    if len(f) == 0:
        return 0
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    g = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, labels = connected_components(g, directed=False)
    return int(np.unique(labels[f[:, 0]]).size)


def n_holes(faces: np.ndarray) -> int:
    """Boundary loops: connected groups of edges used by exactly one face."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    n = int(f.max()) + 1
    keys, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)  # 1-D keys: much faster than axis=0
    once = keys[counts == 1]
    b = np.stack([once // n, once % n], 1)
    if len(b) == 0:
        return 0
    ids, inv = np.unique(b, return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = coo_matrix((np.ones(len(inv), np.int8), (inv[:, 0], inv[:, 1])), shape=(len(ids), len(ids)))
    return int(connected_components(g, directed=False)[0])


def _to_meshset(v, f, colors):
    ml = _ml()
    ms = ml.MeshSet()
    kw = {}
    if colors is not None:
        kw["v_color_matrix"] = np.hstack([colors / 255.0, np.ones((len(colors), 1))]).astype(np.float64)
    ms.add_mesh(ml.Mesh(vertex_matrix=np.asarray(v, np.float64), face_matrix=np.asarray(f, np.int32), **kw))
    return ms


def _from_meshset(ms):
    m = ms.current_mesh()
    v = m.vertex_matrix().copy()
    f = m.face_matrix().astype(np.int64)
    return v, f


def pca_rotation(vertices, faces) -> np.ndarray:
    """Rotation (rows = new axes) putting the longest principal axis on X and the shortest on Z.

    Axis signs are fixed by the third moment (skewness) so the result is deterministic and a second
    alignment of an aligned mesh is the identity: +X towards the heavier tail, +Z towards the lighter
    pole, i.e. the stem-scar depression of a citrus points +Z. Y completes a right-handed frame.
    """
    v = np.asarray(vertices, np.float64)
    tri = v[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    c = tri.mean(axis=1)
    w = area / max(area.sum(), 1e-30)
    mu = (w[:, None] * c).sum(0)
    d = c - mu
    cov = (w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0)
    evals, evecs = np.linalg.eigh(cov)  # ascending
    x, z = evecs[:, 2], evecs[:, 0]
    if (w * (d @ x) ** 3).sum() < 0:
        x = -x
    if (w * (d @ z) ** 3).sum() > 0:
        z = -z
    y = np.cross(z, x)
    return np.stack([x, y, z])


def prepare(
    path,
    obj_id: int = 1,
    out_dir=MODELS,
    target_faces: int = 5000,
    units: str = "auto",
    align: str = "pca",
    binary: bool = False,
    symmetric_z: bool = True,
    eval_dir=None,
) -> PrepareReport:
    """Clean one scan and write its BOP model ``obj_{obj_id:06d}.ply`` and models_info entry into
    ``out_dir``, and the resampled evaluation model into ``eval_dir`` (default: the sibling eval folder)."""
    if target_faces < 4:
        raise MeshError(f"--target-faces must be at least 4, got {target_faces}")
    if units not in ("auto", *UNIT_TO_MM):
        raise MeshError(f"unknown units '{units}'")
    mesh = load_mesh(path)
    v, f, removed, holes_before, holes_closed = _clean(mesh.vertices, mesh.faces, path)
    v, f = _simplify(v, f, target_faces, path)
    units_auto = units == "auto"
    if units_auto:
        units = detect_units(float((v.max(0) - v.min(0)).max()), path)
    v, src_v = _model_frame(v, f, mesh.vertices, UNIT_TO_MM[units], align)

    # 4. colour (nearest original vertex) and normals
    colors = None if mesh.colors is None else mesh.colors[cKDTree(src_v).query(v)[1]]
    out = MeshData(v, f, colors, vertex_normals(v, f))
    import trimesh

    watertight = bool(trimesh.Trimesh(v, f, process=False).is_watertight)
    info = model_info(v, symmetric_z=symmetric_z)
    outputs = _write(out_dir, eval_dir, obj_id, out, info, binary, symmetric_z)
    return PrepareReport(
        input=str(path), faces_before=mesh.n_faces, vertices_before=mesh.n_vertices, faces_after=int(len(f)),
        vertices_after=int(len(v)), components_removed=removed, holes_before=holes_before,
        holes_closed=holes_closed, watertight=watertight, units=units, units_auto=units_auto,
        scale_to_mm=UNIT_TO_MM[units], diameter_mm=info["diameter"], outputs=outputs,
    )


def _clean(v, f, path) -> tuple[np.ndarray, np.ndarray, int, int, int]:
    """1. Clean the dense scan: duplicates, degenerate faces, floating fragments (components spanning less
    than FRAGMENT_PERCENT of the bounding-box diagonal), non-manifold parts; close holes.
    -> (v, f, components removed, holes before closing, holes closed)."""
    ms = _to_meshset(v, f, None)  # colours are transferred back by nearest neighbour at the end
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    if ms.current_mesh().face_number() == 0:
        raise MeshError("every face is degenerate (zero area): nothing left to repair", path)
    v, f = _from_meshset(ms)
    comps_before = n_components(f, len(v))
    ms.meshing_remove_connected_component_by_diameter(mincomponentdiag=ml_percentage(FRAGMENT_PERCENT))
    ms.meshing_repair_non_manifold_edges()
    ms.meshing_repair_non_manifold_vertices()
    v, f = _from_meshset(ms)
    removed = int(comps_before - n_components(f, len(v)))
    holes_before = n_holes(f)
    ms.meshing_close_holes(maxholesize=max(30, int(np.sqrt(len(f)) * 4)), selfintersection=False)
    v, f = _from_meshset(ms)
    return v, f, removed, holes_before, holes_before - n_holes(f)


def _simplify(v, f, target_faces: int, path) -> tuple[np.ndarray, np.ndarray]:
    """2. Simplify to the face budget (fast-simplification), then repair and re-close what it opened."""
    if len(f) > target_faces:
        import fast_simplification

        # aim 2 % low: re-closing holes the decimation may open adds a few faces
        budget = max(4, int(target_faces * 0.98))
        v, f = fast_simplification.simplify(v.astype(np.float32), f.astype(np.int32), 1.0 - budget / len(f))
        v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
        ms = _to_meshset(v, f, None)
        ms.meshing_remove_null_faces()
        ms.meshing_repair_non_manifold_edges()
        ms.meshing_repair_non_manifold_vertices()
        ms.meshing_remove_unreferenced_vertices()
        ms.meshing_close_holes(maxholesize=30, selfintersection=False)
        ms.meshing_re_orient_faces_coherently()
        v, f = _from_meshset(ms)
        if len(f) > target_faces:
            raise MeshError(f"could not reach the face budget ({len(f)} > {target_faces})", path)
    if len(f) == 0:
        raise MeshError("simplification left no faces", path)
    return v, f


def _model_frame(v, f, src_v, scale_to_mm: float, align: str) -> tuple[np.ndarray, np.ndarray]:
    """3. Units -> mm, centre, align (``pca``: see :func:`pca_rotation`), centre again (bbox centre of the
    final frame). ``src_v`` (the scan's own vertices, for the colour transfer) moves with the model."""
    v = v * scale_to_mm
    src_v = src_v * scale_to_mm
    centre = (v.min(0) + v.max(0)) / 2
    v, src_v = v - centre, src_v - centre
    if align == "pca":
        Rm = pca_rotation(v, f)
        v, src_v = v @ Rm.T, src_v @ Rm.T
        c2 = (v.min(0) + v.max(0)) / 2
        v, src_v = v - c2, src_v - c2
    return v, src_v


def _write(out_dir, eval_dir, obj_id: int, out: MeshData, info: dict, binary: bool, symmetric_z: bool) -> list[str]:
    """5. Write the model, the evaluation model and their models_info entries; -> the paths written."""
    out_dir = Path(out_dir)
    eval_dir = Path(eval_dir) if eval_dir else DatasetLayout(out_dir.parent).models_dir(MODELS_EVAL)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        eval_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MeshError(f"cannot create output folder: {exc.strerror}", out_dir) from None
    ev = eval_model(out)
    write_bop_ply(out_dir / model_name(obj_id), out, binary=binary)
    write_bop_ply(eval_dir / model_name(obj_id), ev, binary=binary)
    outputs = []
    for d, m_info in ((out_dir, info), (eval_dir, model_info(ev.vertices, symmetric_z=symmetric_z))):
        update_models_info(d / MODELS_INFO, obj_id, m_info)
        outputs += [str(d / model_name(obj_id)), str(d / MODELS_INFO)]
    return outputs


def ml_percentage(p):
    return _ml().PercentageValue(float(p))


def eval_model(mesh: MeshData, n_edges_across: float = 35.0) -> MeshData:
    """Uniformly resampled copy (isotropic remeshing, edge ~ diagonal / 35) for pose-error evaluation."""
    ml = _ml()
    ms = _to_meshset(mesh.vertices, mesh.faces, None)
    diag = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    ms.meshing_isotropic_explicit_remeshing(iterations=4, targetlen=_pure(ml, diag / n_edges_across))
    v, f = _from_meshset(ms)
    colors = None
    if mesh.colors is not None:
        colors = mesh.colors[cKDTree(mesh.vertices).query(v)[1]]
    return MeshData(v, f, colors, vertex_normals(v, f))


def update_models_info(path, obj_id: int, info: dict) -> None:
    path = Path(path)
    existing = load_models_info(path) if path.exists() else {}
    existing[int(obj_id)] = info
    save_models_info(path, existing)
