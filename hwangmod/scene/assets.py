"""The meshes a scene is built from: fruit models (models/, mm, obj_id per class) and occluders.

Loaded once per job and shared by sampler (convex hulls for collision tests, rasterisation for the
visibility check), annotator (amodal masks) and renderer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from hwangmod.bop.jsonio import load_models_info
from hwangmod.bop.layout import model_name
from hwangmod.bop.ply import MeshData, read_ply_strict
from hwangmod.errors import SpecError


@dataclass
class Shape:
    """A mesh plus its convex hull (halfspaces ``eq @ [p, 1] <= 0`` inside) for collision tests."""

    name: str
    path: str
    mesh: MeshData
    radius: float
    hull_eq: np.ndarray
    probe_pts: np.ndarray  # points tested against other shapes' hulls

    @classmethod
    def load(cls, path, name=None) -> Shape:
        m = read_ply_strict(path, toolkit_types=False)
        v = m.vertices
        hull = ConvexHull(v)
        centroids = v[m.faces].mean(1)
        probes = np.vstack([v, centroids])
        return cls(name or Path(path).stem, str(path), m, float(np.linalg.norm(v, axis=1).max()), hull.equations, probes)


@dataclass
class SceneAssets:
    models: dict[int, Shape]
    models_info: dict[int, dict]
    leaves: list[Shape] = field(default_factory=list)
    branches: list[Shape] = field(default_factory=list)
    models_dir: str = ""
    models_eval_dir: str = ""

    def occluder(self, kind: str, name: str) -> Shape:
        for s in self.leaves if kind == "leaf" else self.branches:
            if s.name == name:
                return s
        raise KeyError(name)


def load_assets(models_dir, occluders_dir, obj_ids, models_eval_dir=None, spec_path=None) -> SceneAssets:
    models_dir, occluders_dir = Path(models_dir), Path(occluders_dir)
    info_path = models_dir / "models_info.json"
    if not info_path.exists():
        raise SpecError(f"{info_path} is missing (run hwangmod mesh prepare)", spec_path, "job.models")
    info = load_models_info(info_path)
    models = {}
    for o in obj_ids:
        p = models_dir / model_name(o)
        if not p.exists():
            raise SpecError(f"model {p} is missing", spec_path, "job.models")
        if o not in info:
            raise SpecError(f"obj_id {o} not in {info_path}", spec_path, "job.models")
        models[o] = Shape.load(p, f"obj_{o:06d}")
    leaves = [Shape.load(p) for p in sorted(occluders_dir.glob("leaf_*.ply"))]
    branches = [Shape.load(p) for p in sorted(occluders_dir.glob("branch_*.ply"))]
    if not leaves:
        raise SpecError(f"no leaf_*.ply meshes in {occluders_dir}", spec_path, "job.occluders")
    return SceneAssets(models, info, leaves, branches, str(models_dir), str(models_eval_dir or ""))


def inside_hull(eq: np.ndarray, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points lie inside the hull grown by ``margin`` (mm)."""
    return (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1) <= margin


def shapes_collide(a: Shape, Ra, ta, sa, b: Shape, Rb, tb, sb, margin: float = 0.0, both: bool = True) -> bool:
    """Mesh-level test: does posed shape a (rotation R, translation t, uniform scale s) penetrate b?

    Probe points (vertices and face centres) of each are tested against the other's convex hull (exact
    for convex shapes such as citrus up to probe spacing; leaves are tested by their probes only).
    """
    if np.linalg.norm(np.asarray(ta) - tb) > a.radius * sa + b.radius * sb + margin:
        return False
    pa = (a.probe_pts * sa) @ np.asarray(Ra).T + ta  # world
    if _probes_inside(pa, b, Rb, tb, sb, margin):
        return True
    if both:
        pb = (b.probe_pts * sb) @ np.asarray(Rb).T + tb
        return _probes_inside(pb, a, Ra, ta, sa, margin)
    return False


def _probes_inside(world_pts, b: Shape, Rb, tb, sb, margin) -> bool:
    """Any of ``world_pts`` inside posed shape b's hull; points outside b's bounding sphere are skipped
    first (exact: the hull lies inside the sphere), so touching shapes cost only their overlap."""
    d = world_pts - tb
    near = np.einsum("ij,ij->i", d, d) <= (b.radius * sb + margin) ** 2
    if not near.any():
        return False
    local = (d[near] @ np.asarray(Rb)) / sb
    return bool(inside_hull(b.hull_eq, local, margin / sb).any())
