"""The meshes a scene is built from: fruit models (the job's models folder, mm, obj_id per class) and occluders.

Loaded once per job and shared by sampler (convex hulls for collision tests, rasterisation for the
visibility check), annotator (amodal masks) and renderer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from hwangmod.bop.dataset import load_models
from hwangmod.bop.layout import model_name
from hwangmod.bop.ply import MeshData, read_ply_strict
from hwangmod.core import exact
from hwangmod.core.errors import FormatError, SpecError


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
        """Read a PLY (mm) and build its hull; ``name`` defaults to the file stem."""
        return cls.from_mesh(read_ply_strict(path, toolkit_types=False), path, name)

    @classmethod
    def from_mesh(cls, m: MeshData, path, name=None) -> Shape:
        v = m.vertices
        hull = ConvexHull(v)
        centroids = v[m.faces].mean(1)
        probes = np.vstack([v, centroids])
        return cls(name or Path(path).stem, str(path), m, float(exact.norm(v, axis=1).max()), hull.equations, probes)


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

    def occluder_shape(self, o: dict) -> Shape:
        """The shape of occluder dict ``o``: by name (leaf_*/branch_* meshes) or, when it carries a
        ``generator``, the mesh that generator regenerates (cached; see :func:`generated_shape`)."""
        g = o.get("generator")
        return self.occluder(o["kind"], o["mesh"]) if g is None else generated_shape(g, o["mesh"])

    def leaf_instances(self, o: dict):
        """(:class:`hwangmod.scene.tree.LeafInstances`, colours (L, 3) uint8) of a tree-leaves occluder whose
        generator has ``leaf_instances`` (mm, the occluder's frame): what :meth:`occluder_shape`'s mesh merges."""
        from hwangmod.scene import tree

        return tree.leaf_instances(o["generator"])


def generated_mesh(gen: dict) -> MeshData:
    """The mesh of a generated occluder (mm, the occluder's own frame): a citrus tree part or the ground."""
    from hwangmod.scene import ground, tree

    if gen.get("kind") == "citrus_tree":
        return tree.tree_parts(gen)[gen["part"]]
    if gen.get("kind") == "ground":
        return ground.ground_mesh(gen)
    raise FormatError(f"unknown occluder generator kind {gen.get('kind')!r}")


def generated_shape(gen: dict, name: str = "generated") -> Shape:
    """A Shape of a generator (mesh, bounding radius; its ``hull_eq`` is the bounding box and its probes the
    vertices), cached by the generator's JSON."""
    return _generated_shape(json.dumps(gen, sort_keys=True), name)


@lru_cache(maxsize=24)  # a scene has 11 generated occluders; a cycle through them must hit
def _generated_shape(gen_json: str, name: str) -> Shape:
    m = generated_mesh(json.loads(gen_json))
    v = m.vertices
    lo, hi = v.min(0), v.max(0)  # "hull": the bounding box (a superset; a tree's real hull is never needed)
    box = np.vstack([np.c_[-np.eye(3), lo], np.c_[np.eye(3), -hi]])
    return Shape(name, "", m, float(exact.norm(v, axis=1).max()), box, v)


def clear_generator_caches() -> None:
    """Forget every regenerated mesh (tree skeletons, leaves and parts, the ground, generated shapes), as in
    a fresh process: for cold-start measurements."""
    from hwangmod.scene import ground, tree

    for f in (tree._skeleton, tree._leaves, tree._tree_parts, ground._ground, _generated_shape):
        f.cache_clear()


def load_assets(models_dir, occluders_dir, obj_ids, models_eval_dir=None, spec_path=None) -> SceneAssets:
    """The job's fruit models (``obj_ids`` from ``models_dir``) and every leaf_*/branch_* mesh of
    ``occluders_dir``. A missing or bad model folder is a SpecError on the job's ``job.models`` key."""
    models_dir, occluders_dir = Path(models_dir), Path(occluders_dir)
    try:
        info, meshes = load_models(models_dir, obj_ids)
    except FormatError as exc:
        raise SpecError(str(exc), spec_path, "job.models") from None
    models = {o: Shape.from_mesh(m, models_dir / model_name(o), Path(model_name(o)).stem) for o, m in meshes.items()}
    leaves = [Shape.load(p) for p in sorted(occluders_dir.glob("leaf_*.ply"))]
    branches = [Shape.load(p) for p in sorted(occluders_dir.glob("branch_*.ply"))]
    if not leaves:
        raise SpecError(f"no leaf_*.ply meshes in {occluders_dir}", spec_path, "job.occluders")
    return SceneAssets(models, info, leaves, branches, str(models_dir), str(models_eval_dir or ""))


INNER_SLACK = 1e-9  # relative: points this much inside the inscribed sphere count as inside without a test
CULL_DIRECTIONS = 64  # facets probed first: the hull's most extreme facet in each of these directions


def inside_hull(eq: np.ndarray, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points (the hull's frame, mm) lie inside the hull (unit-normal halfspaces ``eq``) grown by
    ``margin`` — exactly ``max_f(n_f . p + d_f) <= margin``, computed for fewer (point, facet) pairs.

    Two culls decide most points before that N x F product: a point inside the inscribed sphere (radius
    ``min_f -d_f``, grown by the margin, less :data:`INNER_SLACK`) is inside; a point outside one of ~64
    spread facets (the same values, bit for bit, as the full product's) is outside. Only the rest are
    tested against every facet."""
    return _hull_test(eq, np.asarray(pts, float), margin, first_only=False)


def any_inside_hull(eq: np.ndarray, pts: np.ndarray, margin: float = 0.0) -> bool:
    """``inside_hull(eq, pts, margin).any()``, stopping at the first point known to be inside."""
    return bool(_hull_test(eq, np.asarray(pts, float), margin, first_only=True).any())


def _hull_test(eq, pts, margin, first_only):
    out = np.zeros(len(pts), bool)
    if len(pts) == 0:
        return out
    r_in = float((-eq[:, 3]).min()) + margin
    if r_in > 0:
        out = exact.dot(pts, pts) <= (r_in * (1 - INNER_SLACK)) ** 2
        if first_only and out.any():
            return out
    todo = np.flatnonzero(~out)
    if len(todo) == 0:
        return out
    sub = _spread_facets(eq)
    if len(sub) < len(eq):  # outside one of these facets -> outside the hull
        near = (exact.mm(pts[todo], eq[sub, :3].T) + eq[sub, 3]).max(axis=1) <= margin
        todo = todo[near]
        if len(todo) == 0:
            return out
    out[todo] = (exact.mm(pts[todo], eq[:, :3].T) + eq[:, 3]).max(axis=1) <= margin
    return out


_SPREAD: dict = {}  # (n, hull bytes) -> _spread_facets' answer: a scene tests the same few hulls thousands of times


def _spread_facets(eq: np.ndarray, n: int = CULL_DIRECTIONS) -> np.ndarray:
    """Indices of the facets whose normals lie closest to ``n`` Fibonacci-sphere directions (cached)."""
    if len(eq) <= n:
        return np.arange(len(eq))
    key = (n, np.ascontiguousarray(eq).tobytes())
    if key not in _SPREAD:
        if len(_SPREAD) > 64:
            _SPREAD.clear()
        _SPREAD[key] = _spread_facets_of(eq, n)
    return _SPREAD[key]


def _spread_facets_of(eq: np.ndarray, n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    phi, z = np.pi * (1 + np.sqrt(5.0)) * k, 1 - 2 * k / n
    dirs = np.c_[np.sqrt(1 - z * z) * exact.cos(phi), np.sqrt(1 - z * z) * exact.sin(phi), z]
    return np.unique(np.argmax(exact.mm(dirs, eq[:, :3].T), axis=1))


def shapes_collide(a: Shape, Ra, ta, sa, b: Shape, Rb, tb, sb, margin: float = 0.0, both: bool = True) -> bool:
    """Mesh-level test: does posed shape a (rotation R, translation t, uniform scale s) penetrate b?

    Probe points (vertices and face centres) of each are tested against the other's convex hull (exact
    for convex shapes such as citrus up to probe spacing; leaves are tested by their probes only).
    """
    if exact.norm(np.asarray(ta) - tb) > a.radius * sa + b.radius * sb + margin:
        return False
    pa = (a.probe_pts * sa) @ np.asarray(Ra).T + ta  # world
    if _probes_inside(pa, b, Rb, tb, sb, margin):
        return True
    if both:
        pb = exact.mm(b.probe_pts * sb, np.asarray(Rb).T) + tb
        return _probes_inside(pb, a, Ra, ta, sa, margin)
    return False


def _probes_inside(world_pts, b: Shape, Rb, tb, sb, margin) -> bool:
    """Any of ``world_pts`` inside posed shape b's hull; points outside b's bounding sphere are skipped
    first (exact: the hull lies inside the sphere), so touching shapes cost only their overlap."""
    d = world_pts - tb
    near = exact.dot(d, d) <= (b.radius * sb + margin) ** 2
    if not near.any():
        return False
    local = exact.mm(d[near], np.asarray(Rb)) / sb
    return any_inside_hull(b.hull_eq, local, margin / sb)
