"""Fruit on a generated citrus tree (the ``orchard`` layout): hanging from twig tips by peduncles, and the
collision tests that keep them out of the wood, each other and the leaves. mm, tree-local = world frame
(the main tree stands at the origin), Z up.

A fruit hangs from a twig tip by a peduncle (a short stem, added to the tree's wood) ``peduncle_mm`` long,
stem up, tilted by up to ``sway_deg`` (gravity sway), alone or in clusters on neighbouring twig tips. It is
kept only if it does not interpenetrate the wood (tube probes in the fruit's convex hull, fruit probes inside
a tube), another fruit or peduncle (:func:`hwangmod.scene.assets.shapes_collide`) or the ground; leaves whose
probes (vertices and face centres) enter a fruit's hull grown by :data:`LEAF_FRUIT_MARGIN_MM` are dropped
(the tree generator's ``drop_leaves``). Candidates come from a KD-tree of the leaf bases (scipy's cKDTree,
balls :data:`KD_SLACK_MM` larger) and a neighbour's wood is culled for all fruit at once; the exact tests
then run on the same numbers as a scan of every leaf / segment, so the answers are unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from hwangmod.core import exact
from hwangmod.scene import tree
from hwangmod.scene.assets import any_inside_hull, inside_hull, shapes_collide
from hwangmod.scene.draws import count, pick, uniform
from hwangmod.scene.fruit import stem_up

FRUIT_TRIES = 25  # twig tips / poses tried per fruit before it is left out
NEAR_TIPS = 8  # a cluster's fruit hang from the tips nearest its first fruit's tip
FRONT_FRACTION = 0.8  # fraction of clusters started on the alley side of the crown
PEDUNCLE_RADIUS_MM = 1.6
WOOD_MARGIN_MM = 0.5  # fruit keep this clearance from wood other than their own peduncle
LEAF_FRUIT_MARGIN_MM = 2.0
GROUND_CLEARANCE_MM = 50.0
COARSE_FACETS = 256  # hull facets kept for the fruit collision tests (see coarse)
TUBE_STEP_MM = 2.0  # spacing of the tube probe stations along a segment
KD_SLACK_MM = 1.0  # the KD-trees' candidate balls are this much larger than the exact tests'

INNER_SHELL = 0.75  # "inner" twig tips lie inside the crown ellipsoid shrunk by this factor


def stem_point(shape) -> np.ndarray:
    """The model's stem end (model frame): the highest vertex near the +Z axis."""
    v = shape.mesh.vertices
    near = np.hypot(v[:, 0], v[:, 1]) <= 0.15 * shape.radius
    return np.array([0.0, 0.0, v[near, 2].max() if near.any() else v[:, 2].max()])


def coarse(shape, n: int = COARSE_FACETS):
    """``shape`` with its hull cut down to ~n facets whose normals spread over the sphere: the intersection
    of fewer of the hull's halfspaces contains the hull, so every test stays conservative, and is ~10x faster."""
    cache = shape.__dict__.setdefault("_coarse_hulls", {})  # on the shape: freed with it (a job's assets)
    if n not in cache:
        eq = shape.hull_eq
        if len(eq) > n:
            k = np.arange(n) + 0.5
            phi, z = np.pi * (1 + np.sqrt(5.0)) * k, 1 - 2 * k / n  # Fibonacci sphere directions
            dirs = np.c_[np.sqrt(1 - z * z) * exact.cos(phi), np.sqrt(1 - z * z) * exact.sin(phi), z]
            eq = eq[np.unique(np.argmax(exact.mm(dirs, eq[:, :3].T), axis=1))]
        cache[n] = dataclasses.replace(shape, hull_eq=eq)
    return cache[n]


def _seg_dist(P, a, b):
    """(N, S) distances of points P (N, 3) to segments a -> b (S, 3)."""
    ab = b - a
    w = P[:, None] - a[None]
    s = np.clip((w * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12)[None], 0, 1)
    return exact.norm(w - s[..., None] * ab[None], axis=-1)


def tube_probes(a, b, r, step: float = TUBE_STEP_MM, sides: int = 8) -> np.ndarray:
    """Points on the surfaces (and axes) of tubes a -> b of radius r (one radius per tube)."""
    out = []
    for p0, p1, rr in zip(a, b, r):
        d = p1 - p0
        n = int(np.ceil(exact.norm(d) / step)) + 1
        u = d / max(exact.norm(d), 1e-9)
        e1 = exact.cross(u, [0, 0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0, 0])
        e1 /= exact.norm(e1)
        e2 = exact.cross(u, e1)
        ang = 2 * np.pi * np.arange(sides) / sides
        ring = np.vstack([np.zeros(3), rr * (exact.cos(ang)[:, None] * e1 + exact.sin(ang)[:, None] * e2)])
        st = p0 + np.linspace(0, 1, n)[:, None] * d
        out.append((st[:, None] + ring[None]).reshape(-1, 3))
    return np.vstack(out) if out else np.zeros((0, 3))


def _probe_tree(shape) -> cKDTree:
    """A KD-tree of the shape's probe points (model frame), cached on the shape."""
    kd = shape.__dict__.get("_probe_kd")
    if kd is None:
        kd = shape.__dict__["_probe_kd"] = cKDTree(shape.probe_pts)
    return kd


def _probes_near(shape, R, t, a, b, reach) -> np.ndarray:
    """Indices (ascending) of the shape's probes that may lie within ``reach`` (per segment) of a segment
    a -> b (world frame; the shape posed at R, t): in the model frame, the part of each segment within the
    shape's radius + reach of its centre is covered by balls that a KD-tree of the probes answers (grown by
    :data:`KD_SLACK_MM`). A superset of the probes the exact test can find close."""
    R = np.asarray(R, float)
    la, lb = (a - t) @ R, (b - t) @ R
    kd, got = _probe_tree(shape), [np.zeros(0, np.int64)]
    for p, q, rr in zip(la, lb, reach):
        d = q - p
        L = float(np.sqrt(d @ d))
        u = d / max(L, 1e-9)
        s_mid = -float(p @ u)
        off = p + s_mid * u
        h2 = (shape.radius + rr + KD_SLACK_MM) ** 2 - float(off @ off)
        if h2 < 0:
            continue
        s0, s1 = max(0.0, s_mid - np.sqrt(h2)), min(L, s_mid + np.sqrt(h2))
        if s0 > s1:
            continue
        step = max(2.0 * rr, 4.0)
        k = int(np.ceil((s1 - s0) / step)) + 1
        pts = p + np.linspace(s0, s1, k)[:, None] * u
        got += [np.asarray(g, np.int64) for g in kd.query_ball_point(pts, (s1 - s0) / max(k - 1, 1) / 2 + rr + KD_SLACK_MM)]
    return np.unique(np.concatenate(got))


def fruit_hits_wood(shape, R, t, p0, p1, r, margin: float = WOOD_MARGIN_MM, cand=None) -> bool:
    """Does the posed fruit (hull) interpenetrate any wood tube p0 -> p1 of radius r (mm)? ``cand``: indices
    (ascending) of the segments that can come near the fruit (a superset; default all). Only the probes
    that a KD-tree finds near those segments are measured: the same answer as measuring every probe."""
    if cand is not None:
        p0, p1, r = p0[cand], p1[cand], r[cand]
    if len(p0) == 0:
        return False
    near = _seg_dist(t[None], p0, p1)[0] < shape.radius + r + margin
    if not near.any():
        return False
    a, b, rr = p0[near], p1[near], r[near]
    idx = _probes_near(shape, R, t, a, b, rr + margin)
    P = exact.mm(shape.probe_pts[idx], np.asarray(R).T) + t
    if len(idx) and (_seg_dist(P, a, b) < rr[None] + margin).any():
        return True
    local = exact.mm(tube_probes(a, b, rr) - t, np.asarray(R))
    local = local[exact.dot(local, local) <= (shape.radius + margin) ** 2]
    return any_inside_hull(shape.hull_eq, local, margin)


def hang_fruit(rng, preset: dict, assets, kinds, gen: dict) -> tuple[list, list]:
    """Fruit hanging from twig tips -> (fruits, peduncles [x0, y0, z0, x1, y1, z1, r]).

    A cluster starts at a tip on the alley side (:data:`FRONT_FRACTION` of clusters) or anywhere; with
    ``[orchard] inner_fraction`` > 0 that share starts at an inner tip (inside :data:`INNER_SHELL` of the
    crown ellipsoid) instead. Placed fruit and peduncles are first culled by their bounding spheres (the
    same test the pairwise checks start with), so a tree of hundreds of fruit stays cheap."""
    orc, fr = preset["orchard"], preset["fruit"]
    sk = tree.skeleton(gen["seed"], gen["params"])
    tw = sk.twigs
    term = tw[~np.isin(tw, sk.parent)]
    tips = sk.p1[term]
    wood_r = np.maximum(sk.r0, sk.r1)
    front = np.flatnonzero(tips[:, 1] < -0.2 * sk.radii[1])
    q = (tips - sk.centre) / sk.radii
    inner = np.flatnonzero(exact.dot(q, q) < INNER_SHELL**2)
    inner_p = float(orc.get("inner_fraction", 0.0))
    fruits, peduncles, placed = [], [], []
    centres, radii = np.zeros((0, 3)), np.zeros(0)
    wood_kd, wood_half = cKDTree((sk.p0 + sk.p1) / 2), np.sqrt(((sk.p1 - sk.p0) ** 2).sum(1)).max() / 2
    wood_reach = wood_half + max(wood_r.max(), PEDUNCLE_RADIUS_MM) + WOOD_MARGIN_MM + KD_SLACK_MM
    for _ in range(count(rng, orc["clusters"])):
        if inner_p > 0 and len(inner) and rng.random() < inner_p:  # no draw at all with the default 0
            pool = inner
        else:
            pool = front if (len(front) and rng.random() < FRONT_FRACTION) else np.arange(len(tips))
        first = tips[pick(rng, list(pool))]
        near = np.argsort(exact.norm(tips - first, axis=1))[: int(orc.get("near_tips", NEAR_TIPS))]
        for _ in range(count(rng, orc["fruit_per_cluster"])):
            o = kinds.draw_obj_id(rng)
            shape = coarse(assets.models[o])
            stem = stem_point(shape)
            for _ in range(int(orc.get("fruit_tries", FRUIT_TRIES))):
                A = tips[pick(rng, list(near))]
                R = stem_up(rng, orc["sway_deg"])
                top = A - R[:, 2] * uniform(rng, orc["peduncle_mm"])
                t = top - exact.mm(R, stem)
                if t[2] - shape.radius < GROUND_CLEARANCE_MM:
                    continue
                close = np.flatnonzero(exact.norm(centres - t, axis=1) <= shape.radius + radii + fr["clearance_mm"])
                if any(shapes_collide(shape, R, t, 1.0, *placed[i], 1.0, fr["clearance_mm"]) for i in close):
                    continue
                ped = np.asarray(peduncles).reshape(-1, 7)
                cand = np.r_[np.sort(np.asarray(wood_kd.query_ball_point(t, shape.radius + wood_reach), np.int64)),
                             len(sk.p0) + np.arange(len(ped))]  # skeleton segments near t, every peduncle
                if fruit_hits_wood(shape, R, t, np.vstack([sk.p0, ped[:, :3]]), np.vstack([sk.p1, ped[:, 3:6]]),
                                   np.r_[wood_r, ped[:, 6]], cand=cand):
                    continue
                new = (A[None], top[None], np.array([PEDUNCLE_RADIUS_MM]))
                close = np.flatnonzero(_seg_dist(centres, *new[:2])[:, 0] < radii + PEDUNCLE_RADIUS_MM + WOOD_MARGIN_MM)
                if any(fruit_hits_wood(*placed[i], *new) for i in close):
                    continue
                placed.append((shape, R, t))
                centres, radii = np.vstack([centres, t]), np.r_[radii, shape.radius]
                peduncles.append([float(x) for x in (*A, *top)] + [PEDUNCLE_RADIUS_MM])
                fruits.append({"obj_id": int(o), "R": R, "t": t, "appearance": kinds.appearance(rng, o)})
                break
    return fruits, peduncles


def clear_of_neighbour(fruits, assets, ngen: dict, Rn, tn) -> list[bool]:
    """Which fruit (world frame) keep clear of a neighbour tree's wood (``ngen`` posed at Rn, tn, mm).
    The first cull of :func:`fruit_hits_wood` (fruit centre to every segment) runs for all fruit at once."""
    sk = tree.wood_segments(ngen)
    wood_r = np.maximum(sk.r0, sk.r1)
    Rn = np.asarray(Rn, float)
    if not fruits:
        return []
    shapes = [coarse(assets.models[fu["obj_id"]]) for fu in fruits]
    ts = [exact.mm(Rn.T, fu["t"] - tn) for fu in fruits]  # into the neighbour's frame
    reach = np.array([s.radius for s in shapes])[:, None] + wood_r[None] + WOOD_MARGIN_MM
    near = np.zeros(len(fruits), bool)
    for a in range(0, len(fruits), 64):  # (fruit, segment) distances in blocks: bounded memory
        near[a : a + 64] = (_seg_dist(np.array(ts[a : a + 64]), sk.p0, sk.p1) < reach[a : a + 64]).any(1)
    return [not (nr and fruit_hits_wood(s, exact.mm(Rn.T, fu["R"]), t, sk.p0, sk.p1, wood_r))
            for fu, s, t, nr in zip(fruits, shapes, ts, near)]


def leaves_touching_fruit(gen: dict, fruits, assets, margin: float = LEAF_FRUIT_MARGIN_MM, pose=None) -> list[int]:
    """Indices of the tree's leaves whose vertices or face centres enter a fruit's hull grown by margin;
    ``pose`` (R, t): the tree's pose in the world (fruit are in world coordinates), default the origin."""
    return union_of_hits(leaf_hits(gen, fruits, assets, margin, pose))


def union_of_hits(hits) -> list[int]:
    """The sorted union of :func:`leaf_hits`' per-fruit index arrays (``drop_leaves``)."""
    return [int(i) for i in np.unique(np.concatenate([np.zeros(0, np.int64), *hits]))]


def leaf_hits(gen: dict, fruits, assets, margin: float = LEAF_FRUIT_MARGIN_MM, pose=None) -> list[np.ndarray]:
    """Per fruit, the indices of the tree's leaves that touch it (see :func:`leaves_touching_fruit`), so a
    caller that drops fruit later can take the union over the rest without testing again."""
    if pose is not None:
        Rn = np.asarray(pose[0], float)
        fruits = [dict(fu, R=exact.mm(Rn.T, fu["R"]), t=exact.mm(Rn.T, fu["t"] - pose[1])) for fu in fruits]
    lv = tree.leaves(gen["seed"], gen["params"], gen["lod"], bool(gen.get("leaf_instances", False)))
    if not fruits or len(lv.verts) == 0:
        return [np.zeros(0, np.int64) for _ in fruits]
    f = tree.leaf_faces()
    reach = exact.norm(lv.verts - lv.base[:, None], axis=2).max(1)
    shapes = [coarse(assets.models[fu["obj_id"]]) for fu in fruits]
    ball = np.array([s.radius for s in shapes]) + reach.max() + margin + KD_SLACK_MM
    near_lists = cKDTree(lv.base).query_ball_point(np.array([fu["t"] for fu in fruits]), ball)
    out = []
    for fu, shape, near in zip(fruits, shapes, near_lists):  # the KD-tree's balls hold every candidate
        near = np.sort(np.asarray(near, np.int64))
        cand = near[exact.norm(lv.base[near] - fu["t"], axis=1) < shape.radius + reach[near] + margin]
        if len(cand) == 0:
            out.append(cand)
            continue
        probes = np.concatenate([lv.verts[cand], lv.verts[cand][:, f].mean(2)], axis=1)  # (C, P, 3)
        local = exact.mm(probes - fu["t"], np.asarray(fu["R"])).reshape(-1, 3)
        hit = exact.dot(local, local) <= (shape.radius + margin) ** 2
        hit[hit] = inside_hull(shape.hull_eq, local[hit], margin)
        out.append(cand[hit.reshape(len(cand), -1).any(1)])
    return out
