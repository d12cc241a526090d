"""A seeded procedural citrus tree (pure numpy): tapered wood tubes and merged leaves with petioles.

Tree-local frame: millimetres, Z up, the trunk base at the origin (the trunk starts ``TRUNK_SINK_MM`` below
the ground so it meets any ground mesh). A tree is fully described by a JSON-able *generator* dict (see
:class:`hwangmod.scene.spec.TreeGenerator`): ``seed`` and ``params`` give the skeleton and leaves, ``lod``
thins leaves and drops twig tubes for cheap neighbour trees, ``peduncles`` adds the fruit stems to the wood
and ``drop_leaves`` removes the leaves (by index) that would touch a fruit. :func:`tree_parts` regenerates
the identical meshes from it (cached).

Structure: trunk (3 segments) -> ``scaffolds`` scaffold branches -> secondaries -> tertiaries -> twigs, each
a chain of straight segments whose radius tapers linearly; a child starts no thicker than
``CHILD_RADIUS_RATIO`` x its parent at the branching point. Branch lengths are drawn relative to the distance
to the crown (an ellipsoid of vertical radius ``(height - trunk_height) / 2``, horizontal ``crown_ratio`` x
that), so twigs end near the crown surface: a dense, roughly spherical canopy.

Leaves: nodes along twigs carry 1-3 leaves each; a leaf's petiole starts on the twig's surface (axis point +
radius x a unit normal), then a winged petiole and an elliptic-lanceolate blade (V-folded, tip curled),
:data:`LEAF_VERTS` vertices and :data:`LEAF_FACES` triangles, front (+Z of the leaf frame, roughly skywards)
by winding. A generator with ``"leaf_instances": true`` shares :data:`LEAF_PROTOTYPES` blade shapes
among all its leaves (each leaf keeps its frame, length and colour): the renderer instances them
(:func:`leaf_instances`), every other consumer sees the same leaves merged into one mesh.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hwangmod.bop.ply import MeshData
from hwangmod.core import exact

TREE_VERSION = 1
TRUNK_SINK_MM = 60.0
CHILD_RADIUS_RATIO = 0.6  # a child branch's start radius <= this x the parent's radius where it branches
TWIG_RADIUS_MM = (1.2, 3.0)  # twig radius at the tip .. at most at the base
LEVEL_SEGMENTS = (4, 3, 2, 2)  # segments per chain: scaffold, secondary, tertiary, twig
LEVEL_CHILDREN = (2, 2, 2)  # children per segment end of scaffold, secondary, tertiary chains
LEVEL_REACH = ((0.55, 0.75), (0.6, 0.85), (0.7, 0.95))  # chain length / distance to the crown surface
TWIG_LENGTH_MM = (60.0, 160.0)
BEND = (0.12, 0.2, 0.25, 0.3)  # random bend per segment (radians, roughly), by level
OUTWARD_PULL = (0.15, 0.25, 0.35, 0.5)  # pull of each segment towards the outside of the crown, by level
BRANCH_ANGLE_DEG = (30.0, 65.0)
LEAF_STATIONS = 8  # blade stations (3 vertices each) between the petiole and the tip
LEAF_VERTS = 2 + 3 * LEAF_STATIONS + 1
LEAF_FACES = 3 + 4 * (LEAF_STATIONS - 1) + 2
LEAF_PROTOTYPES = 8  # instanced leaves (generator ``leaf_instances``): blade shapes shared by all leaves
LEAF_ANGLE_DEG = (35.0, 70.0)  # leaf axis from the twig axis
PETIOLE_HALF_WIDTH_MM = (0.8, 2.2)  # at the twig .. at the blade (the winged petiole)
BARK_RGB = np.array([96, 82, 66])
TWIG_RGB = np.array([88, 112, 52])
LEAF_RGB = np.array([34, 72, 24])
YOUNG_LEAF_RGB = np.array([92, 130, 40])


@dataclass(frozen=True)
class Skeleton:
    """Wood segments (tree-local mm): ends ``p0``/``p1`` (S, 3), radii ``r0``/``r1`` (S,), ``level`` (S,)
    (0 trunk, 1 scaffold, 2 secondary, 3 tertiary, 4 twig, 5 peduncle), ``parent`` (S,) segment index
    (-1 for the trunk base); crown ellipsoid ``centre`` (3,) and ``radii`` (3,)."""

    p0: np.ndarray
    p1: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    level: np.ndarray
    parent: np.ndarray
    centre: np.ndarray
    radii: np.ndarray

    @property
    def twigs(self) -> np.ndarray:
        return np.flatnonzero(self.level == 4)


def _unit(v):
    return v / exact.norm(v, axis=-1, keepdims=True)


def _perp(d, rng):
    """A random unit vector perpendicular to unit vector d."""
    a = rng.normal(size=3)
    a -= exact.dot(a, d) * d
    return a / exact.norm(a)


def _to_surface(p, d, c, radii) -> float:
    """Distance from p along unit d to the crown ellipsoid (0 when p is outside and d points away)."""
    q, e = (p - c) / radii, d / radii
    a, b, cc = exact.dot(e, e), exact.dot(q, e), exact.dot(q, q) - 1.0
    disc = b * b - a * cc
    return max(0.0, (-b + np.sqrt(disc)) / a) if disc > 0 else 0.0


SKELETON_PARAMS = ("height_mm", "trunk_height_mm", "trunk_radius_mm", "scaffolds", "crown_ratio")


def skeleton(seed: int, params: dict) -> Skeleton:
    """The tree's wood (deterministic in ``seed`` and the :data:`SKELETON_PARAMS` of ``params``; cached on
    those alone, so a generator whose leaf keys change later, e.g. ``[tree] lai``, reuses it)."""
    return _skeleton(int(seed), json.dumps({k: params[k] for k in SKELETON_PARAMS}, sort_keys=True))


@lru_cache(maxsize=12)
def _skeleton(seed: int, params_json: str) -> Skeleton:
    p = json.loads(params_json)
    rng = np.random.default_rng(seed)
    H, th, tr = p["height_mm"], p["trunk_height_mm"], p["trunk_radius_mm"]
    rz = (H - th) / 2 * 1.08
    radii = np.array([rz * p["crown_ratio"], rz * p["crown_ratio"], rz])
    c = np.array([0.0, 0.0, H - rz])
    segs: list[tuple] = []  # (p0, p1, r0, r1, level, parent)

    def chain(start, d, length, ra, rb, level, parent, nseg):
        pts, out = [start], []
        step = length / nseg
        for k in range(nseg):
            out_dir = (pts[-1] - c) / radii
            d = _unit(d + rng.normal(0, BEND[level - 1], 3) + OUTWARD_PULL[level - 1] * _unit(out_dir + 1e-9))
            b = pts[-1] + d * step
            r_a, r_b = ra + (rb - ra) * k / nseg, ra + (rb - ra) * (k + 1) / nseg
            segs.append((pts[-1], b, r_a, r_b, level, parent if k == 0 else out[-1]))
            out.append(len(segs) - 1)
            pts.append(b)
        return out

    # trunk
    lean = np.append(rng.normal(0, 0.06, 2), 1.0)
    a = np.array([0.0, 0.0, -TRUNK_SINK_MM])
    prev = -1
    for k in range(3):
        b = a + lean * (th + TRUNK_SINK_MM) / 3 / lean[2]
        segs.append((a, b, tr * (1 - 0.1 * k), tr * (1 - 0.1 * (k + 1)), 0, prev))
        prev, a = len(segs) - 1, b
    top, r_top = a, tr * 0.7
    n_sc, twig_seeds = int(p["scaffolds"]), []
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n_sc):
        az = az0 + 2 * np.pi * i / n_sc + rng.uniform(-0.3, 0.3)
        el = exact.radians(rng.uniform(35, 65))
        d = np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
        reach = _to_surface(top, d, c, radii)
        length = max(150.0, reach * rng.uniform(*LEVEL_REACH[0]))
        r0 = min(r_top * CHILD_RADIUS_RATIO * 1.3, r_top)
        _grow(chain(top, d, length, r0, r0 * 0.45, 1, prev, LEVEL_SEGMENTS[0]), 1, segs, chain, rng, c, radii,
              twig_seeds)
    tw = _twigs(rng, twig_seeds, c, radii, len(segs))
    arr = [np.concatenate([np.array(a), b]) for a, b in zip(zip(*segs), tw)]
    return Skeleton(arr[0], arr[1], arr[2].astype(float), arr[3].astype(float), arr[4].astype(int),
                    arr[5].astype(int), c, radii)


def _grow(chain_ids, level, segs, chain, rng, c, radii, twig_seeds=None):
    """Children of a chain (level 1..3): at every segment end, LEVEL_CHILDREN[level - 1] branches. Twigs
    (children of level 3) are collected in ``twig_seeds`` and grown together by :func:`_twigs`."""
    for k, si in enumerate(chain_ids):
        p0, p1, _, rb, _, _ = segs[si]
        d_parent = _unit(p1 - p0)
        n = LEVEL_CHILDREN[level - 1] + (1 if k == len(chain_ids) - 1 and level == 3 else 0)
        for _ in range(n):
            if level == 3:
                twig_seeds.append((si, p1, d_parent, min(rb * CHILD_RADIUS_RATIO, TWIG_RADIUS_MM[1])))
                continue
            ang = exact.radians(rng.uniform(*BRANCH_ANGLE_DEG))
            d = _unit(exact.cos(ang) * d_parent + exact.sin(ang) * _perp(d_parent, rng))
            r0 = rb * CHILD_RADIUS_RATIO
            reach = _to_surface(p1, d, c, radii)
            length = max(80.0, reach * rng.uniform(*LEVEL_REACH[level]))
            ids = chain(p1, d, length, r0, max(r0 * 0.5, min(r0, TWIG_RADIUS_MM[1])), level + 1, si, LEVEL_SEGMENTS[level])
            _grow(ids, level + 1, segs, chain, rng, c, radii, twig_seeds)


def _twigs(rng, seeds, c, radii, first_index):
    """All twigs at once: chains of LEVEL_SEGMENTS[3] segments from (parent, start, parent dir, radius)."""
    par = np.array([s[0] for s in seeds])
    start = np.array([s[1] for s in seeds])
    dpar = np.array([s[2] for s in seeds])
    r0 = np.array([s[3] for s in seeds])
    m, nseg = len(seeds), LEVEL_SEGMENTS[3]
    ang = exact.radians(rng.uniform(*BRANCH_ANGLE_DEG, m))
    a = rng.normal(size=(m, 3))
    a = _unit(a - (a * dpar).sum(1, keepdims=True) * dpar)
    d = _unit(exact.cos(ang)[:, None] * dpar + exact.sin(ang)[:, None] * a)
    step = rng.uniform(*TWIG_LENGTH_MM, m) / nseg
    r1 = np.minimum(r0, TWIG_RADIUS_MM[0])
    out, pts, prev = [], start, par
    for k in range(nseg):
        d = _unit(d + rng.normal(0, BEND[3], (m, 3)) + OUTWARD_PULL[3] * _unit((pts - c) / radii + 1e-9))
        b = pts + d * step[:, None]
        ra, rb = r0 + (r1 - r0) * k / nseg, r0 + (r1 - r0) * (k + 1) / nseg
        idx = first_index + k * m + np.arange(m)
        out.append((pts, b, ra, rb, np.full(m, 4), prev))
        pts, prev = b, idx
    return [np.concatenate([o[i] for o in out]) for i in range(6)]


# ---------------------------------------------------------------- leaves


@dataclass(frozen=True)
class LeafInstances:
    """Leaves as instances of a few prototype leaves: ``protos`` (P, LEAF_VERTS, 3) mm in the leaf frame (x
    along the leaf, z its front), ``which`` (L,) each leaf's prototype, ``frame`` (L, 3, 3) whose columns are
    the leaf's x, y, z axes (tree-local) times its uniform scale, ``base`` (L, 3) mm: a leaf's vertices are
    ``base + frame @ protos[which]``."""

    protos: np.ndarray
    which: np.ndarray
    frame: np.ndarray
    base: np.ndarray

    def take(self, keep) -> LeafInstances:
        return LeafInstances(self.protos, self.which[keep], self.frame[keep], self.base[keep])


@dataclass(frozen=True)
class Leaves:
    """All leaves of a tree (before ``drop_leaves``): ``verts`` (L, LEAF_VERTS, 3) mm, ``base`` (L, 3) the
    petiole's start, ``segment`` (L,) the twig segment it grows on, ``colors`` (L, 3) uint8; ``instances``
    when the leaves are instances of :data:`LEAF_PROTOTYPES` prototypes (then ``verts`` are those instances)."""

    verts: np.ndarray
    base: np.ndarray
    segment: np.ndarray
    colors: np.ndarray
    instances: LeafInstances | None = None


def leaf_faces() -> np.ndarray:
    """Triangles of one leaf (vertex order of :func:`_leaf_local`), front = +Z of the leaf frame."""
    f = [(0, 1, 3), (0, 3, 2), (1, 4, 3)]  # petiole: base L/R = 0/1, station 0 L/M/R = 2/3/4 ... (L is +y)
    for k in range(LEAF_STATIONS - 1):
        a, b = 2 + 3 * k, 2 + 3 * (k + 1)
        f += [(a, a + 1, b + 1), (a, b + 1, b), (a + 1, a + 2, b + 2), (a + 1, b + 2, b + 1)]
    a, tip = 2 + 3 * (LEAF_STATIONS - 1), LEAF_VERTS - 1
    f += [(a, a + 1, tip), (a + 1, a + 2, tip)]
    return np.array(f, np.int64)


def _leaf_local(rng, n: int, p: dict) -> np.ndarray:
    """(n, LEAF_VERTS, 3) leaves in their own frame: x along the leaf from the petiole base, y across (+y
    left), z the front normal."""
    Lb = rng.uniform(*p["leaf_length_mm"], n)
    W = Lb * rng.uniform(*p["leaf_width_ratio"], n)
    Lp = rng.uniform(*p["petiole_mm"], n)
    fold = rng.uniform(0.05, 0.3, n)  # V-fold: edge height per unit half-width
    curl = rng.uniform(-0.12, 0.2, n)  # tip drop / rise as a fraction of the blade length
    s = np.arange(LEAF_STATIONS) / LEAF_STATIONS  # blade stations, tip at s = 1
    prof = exact.power(exact.sin(np.pi * exact.power(s, 0.8)), 0.85)  # elliptic-lanceolate: widest at ~40 %, acute tip
    half = np.maximum(W[:, None] / 2 * prof[None], PETIOLE_HALF_WIDTH_MM[1])  # (n, S)
    x = Lp[:, None] + s[None] * Lb[:, None]
    zc = -curl[:, None] * (s[None] ** 2) * Lb[:, None]
    v = np.zeros((n, LEAF_VERTS, 3))
    v[:, 0] = np.c_[np.zeros(n), np.full(n, PETIOLE_HALF_WIDTH_MM[0]), np.zeros(n)]
    v[:, 1] = np.c_[np.zeros(n), np.full(n, -PETIOLE_HALF_WIDTH_MM[0]), np.zeros(n)]
    for j, side in enumerate((1.0, 0.0, -1.0)):
        v[:, 2 + j : 2 + 3 * LEAF_STATIONS : 3, 0] = x
        v[:, 2 + j : 2 + 3 * LEAF_STATIONS : 3, 1] = side * half
        v[:, 2 + j : 2 + 3 * LEAF_STATIONS : 3, 2] = zc + abs(side) * fold[:, None] * half
    v[:, -1] = np.c_[Lp + Lb, np.zeros(n), -curl * Lb]
    return v


def leaves(seed: int, params: dict, lod: float = 1.0, instanced: bool = False) -> Leaves:
    """The tree's leaves (deterministic in seed, params, lod; independent of peduncles / drop_leaves).
    ``instanced``: the same leaf frames, stations and colours, but every blade one of
    :data:`LEAF_PROTOTYPES` prototype shapes scaled to the leaf's length (a renderer can instance them)."""
    return _leaves(int(seed), json.dumps(params, sort_keys=True), float(lod), bool(instanced))


@lru_cache(maxsize=12)
def _leaves(seed: int, params_json: str, lod: float, instanced: bool = False) -> Leaves:
    p = json.loads(params_json)
    sk = skeleton(seed, p)
    rng = np.random.default_rng([seed, 7])
    tw = sk.twigs
    nodes = rng.poisson(p["leaf_nodes_per_twig_segment"] * lod, len(tw))
    node_seg = np.repeat(tw, nodes)
    node_s = 1.0 - exact.power(rng.uniform(0, 0.9, len(node_seg)), 1.5)  # nodes crowd towards the twig's end
    per_node = rng.integers(1, 4, len(node_seg))
    seg = np.repeat(node_seg, per_node)
    s = np.repeat(node_s, per_node)
    m = len(seg)
    phi0 = np.repeat(rng.uniform(0, 2 * np.pi, len(node_seg)), per_node)
    j = np.arange(m) - np.repeat(np.cumsum(per_node) - per_node, per_node)  # leaf number within its node
    phi = phi0 + j * 2 * np.pi / np.repeat(per_node, per_node) + rng.normal(0, 0.3, m)
    u = _unit(sk.p1[seg] - sk.p0[seg])
    e1 = _unit(exact.cross(u, np.where(np.abs(u[:, 2:3]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]])))
    e2 = exact.cross(u, e1)
    nrm = exact.cos(phi)[:, None] * e1 + exact.sin(phi)[:, None] * e2
    axis_pt = sk.p0[seg] + s[:, None] * (sk.p1[seg] - sk.p0[seg])
    r = sk.r0[seg] + s * (sk.r1[seg] - sk.r0[seg])
    base = axis_pt + r[:, None] * nrm
    ang = exact.radians(rng.uniform(*LEAF_ANGLE_DEG, m))
    x = _unit(exact.cos(ang)[:, None] * u + exact.sin(ang)[:, None] * nrm + [0, 0, -1] * rng.uniform(0, 0.5, (m, 1)))
    up = _unit(np.array([0, 0, 1.0]) + 0.7 * rng.normal(size=(m, 3)))
    z = up - (up * x).sum(1, keepdims=True) * x
    bad = exact.norm(z, axis=1) < 1e-3
    z[bad] = nrm[bad] - (nrm[bad] * x[bad]).sum(1, keepdims=True) * x[bad]
    z = _unit(z)
    y = exact.cross(z, x)
    local = _leaf_local(rng, m, p)
    inst = None
    if instanced:  # prototypes from their own generator; each leaf keeps its frame and its length
        protos = _leaf_local(np.random.default_rng([seed, 13]), LEAF_PROTOTYPES, p)
        which = np.arange(m) % LEAF_PROTOTYPES
        scale = local[:, -1, 0] / protos[which, -1, 0]
        inst = LeafInstances(protos, which, np.stack([x, y, z], axis=2) * scale[:, None, None], base)
        local = protos[which] * scale[:, None, None]
    verts = base[:, None] + local[..., :1] * x[:, None] + local[..., 1:2] * y[:, None] + local[..., 2:] * z[:, None]
    young = rng.random(m) < 0.1
    col = np.where(young[:, None], YOUNG_LEAF_RGB, LEAF_RGB) * rng.uniform(0.8, 1.25, (m, 1))
    col = np.clip(col + rng.normal(0, 4, (m, 3)), 0, 255).astype(np.uint8)
    return Leaves(verts, base, seg, col, inst)


# ---------------------------------------------------------------- meshes


def _tubes(p0, p1, r0, r1, colors, sides):
    """Open tubes (no caps) around segments p0 -> p1, ``sides`` vertices per ring -> (verts, faces, colours)."""
    n = len(p0)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3), np.uint8)
    d = _unit(p1 - p0)
    e1 = _unit(exact.cross(d, np.where(np.abs(d[:, 2:3]) < 0.9, [[0, 0, 1.0]], [[1.0, 0, 0]])))
    e2 = exact.cross(d, e1)
    a = 2 * np.pi * np.arange(sides) / sides
    ring = exact.cos(a)[None, :, None] * e1[:, None] + exact.sin(a)[None, :, None] * e2[:, None]  # (n, sides, 3)
    v = np.concatenate([p0[:, None] + r0[:, None, None] * ring, p1[:, None] + r1[:, None, None] * ring], 1)
    k = np.arange(sides)
    k1 = (k + 1) % sides
    quad = np.concatenate([np.c_[k, k1, sides + k1], np.c_[k, sides + k1, sides + k]])  # outward winding
    f = (quad[None] + (2 * sides * np.arange(n))[:, None, None]).reshape(-1, 3)
    c = np.repeat(colors, 2 * sides, axis=0)
    return v.reshape(-1, 3), f, c


def _wood_colours(rng, r, level):
    g = np.clip((r - TWIG_RADIUS_MM[1]) / 4.0, 0, 1)[:, None]  # thin wood is green
    col = g * BARK_RGB + (1 - g) * TWIG_RGB
    col = np.where((level == 5)[:, None], TWIG_RGB * 1.1, col)
    return np.clip(col * rng.uniform(0.85, 1.15, (len(r), 1)), 0, 255).astype(np.uint8)


def wood_segments(gen: dict) -> Skeleton:
    """The skeleton plus the generator's peduncles (level 5), i.e. all the wood of the tree."""
    sk = skeleton(gen["seed"], gen["params"])
    ped = np.asarray(gen.get("peduncles", []), float).reshape(-1, 7)
    if len(ped) == 0:
        return sk
    return Skeleton(np.vstack([sk.p0, ped[:, :3]]), np.vstack([sk.p1, ped[:, 3:6]]), np.r_[sk.r0, ped[:, 6]],
                    np.r_[sk.r1, ped[:, 6]], np.r_[sk.level, np.full(len(ped), 5)],
                    np.r_[sk.parent, np.full(len(ped), -1)], sk.centre, sk.radii)


def tree_parts(gen: dict) -> dict[str, MeshData]:
    """{"wood": MeshData, "leaves": MeshData} of a tree generator (mm, tree-local, vertex colours)."""
    return _tree_parts(json.dumps({k: v for k, v in gen.items() if k != "part"}, sort_keys=True))


@lru_cache(maxsize=12)
def _tree_parts(gen_json: str) -> dict[str, MeshData]:
    gen = json.loads(gen_json)
    lod = float(gen.get("lod", 1.0))
    sk = wood_segments(gen)
    rng = np.random.default_rng([int(gen["seed"]), 11])
    cols = _wood_colours(rng, sk.r0, sk.level)
    keep = sk.level < 4 if lod < 1.0 else np.ones(len(sk.r0), bool)  # cheap trees: no twig tubes
    vs, fs, cs, off = [], [], [], 0
    for sel, sides in ((keep & (sk.r0 > 6), 8 if lod >= 1 else 5), (keep & (sk.r0 <= 6), 6 if lod >= 1 else 4)):
        v, f, c = _tubes(sk.p0[sel], sk.p1[sel], sk.r0[sel], sk.r1[sel], cols[sel], sides)
        vs.append(v)
        fs.append(f + off)
        cs.append(c)
        off += len(v)
    wood = MeshData(np.vstack(vs), np.vstack(fs), np.vstack(cs))
    lv = leaves(gen["seed"], gen["params"], lod, bool(gen.get("leaf_instances", False)))
    mask = _kept_leaves(gen, len(lv.verts))
    v = lv.verts[mask]
    f = (leaf_faces()[None] + (LEAF_VERTS * np.arange(len(v)))[:, None, None]).reshape(-1, 3)
    c = np.repeat(lv.colors[mask], LEAF_VERTS, axis=0)
    return {"wood": wood, "leaves": MeshData(v.reshape(-1, 3), f, c)}


def _kept_leaves(gen: dict, n: int) -> np.ndarray:
    mask = np.ones(n, bool)
    mask[np.asarray(gen.get("drop_leaves", []), int)] = False
    return mask


def leaf_instances(gen: dict) -> tuple[LeafInstances, np.ndarray]:
    """(instances, colours (L, 3) uint8) of a tree generator with ``leaf_instances`` (mm, tree-local), the
    ``drop_leaves`` removed: the leaves :func:`tree_parts` merges into its "leaves" mesh, as instances."""
    lv = leaves(gen["seed"], gen["params"], float(gen.get("lod", 1.0)), True)
    keep = _kept_leaves(gen, len(lv.verts))
    return lv.instances.take(keep), lv.colors[keep]
