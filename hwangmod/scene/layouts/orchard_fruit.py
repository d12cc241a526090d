"""Fruit on a generated citrus tree (the ``orchard`` layout): hanging from twig tips by peduncles, and the
collision tests that keep them out of the wood, each other and the leaves. mm, tree-local = world frame
(the main tree stands at the origin), Z up.

A fruit hangs from a twig tip by a peduncle (a short stem, added to the tree's wood) ``peduncle_mm`` long,
stem up, tilted by up to ``sway_deg`` (gravity sway), alone or in clusters on neighbouring twig tips. It is
kept only if it does not interpenetrate the wood (tube probes in the fruit's convex hull, fruit probes inside
a tube), another fruit or peduncle (:func:`hwangmod.scene.assets.shapes_collide`) or the ground; leaves whose
probes (vertices and face centres) enter a fruit's hull grown by :data:`LEAF_FRUIT_MARGIN_MM` are dropped
(the tree generator's ``drop_leaves``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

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


def fruit_hits_wood(shape, R, t, p0, p1, r, margin: float = WOOD_MARGIN_MM) -> bool:
    """Does the posed fruit (hull) interpenetrate any wood tube p0 -> p1 of radius r (mm)?"""
    if len(p0) == 0:
        return False
    near = _seg_dist(t[None], p0, p1)[0] < shape.radius + r + margin
    if not near.any():
        return False
    a, b, rr = p0[near], p1[near], r[near]
    P = exact.mm(shape.probe_pts, np.asarray(R).T) + t
    if (_seg_dist(P, a, b) < rr[None] + margin).any():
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
                if fruit_hits_wood(shape, R, t, np.vstack([sk.p0, ped[:, :3]]), np.vstack([sk.p1, ped[:, 3:6]]),
                                   np.r_[wood_r, ped[:, 6]]):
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
    """Which fruit (world frame) keep clear of a neighbour tree's wood (``ngen`` posed at Rn, tn, mm)."""
    sk = tree.wood_segments(ngen)
    wood_r = np.maximum(sk.r0, sk.r1)
    Rn = np.asarray(Rn, float)
    out = []
    for fu in fruits:
        shape = coarse(assets.models[fu["obj_id"]])
        t = exact.mm(Rn.T, fu["t"] - tn)  # into the neighbour's frame
        out.append(not fruit_hits_wood(shape, exact.mm(Rn.T, fu["R"]), t, sk.p0, sk.p1, wood_r))
    return out


def leaves_touching_fruit(gen: dict, fruits, assets, margin: float = LEAF_FRUIT_MARGIN_MM, pose=None) -> list[int]:
    """Indices of the tree's leaves whose vertices or face centres enter a fruit's hull grown by margin;
    ``pose`` (R, t): the tree's pose in the world (fruit are in world coordinates), default the origin."""
    if pose is not None:
        Rn = np.asarray(pose[0], float)
        fruits = [dict(fu, R=exact.mm(Rn.T, fu["R"]), t=exact.mm(Rn.T, fu["t"] - pose[1])) for fu in fruits]
    lv = tree.leaves(gen["seed"], gen["params"], gen["lod"], bool(gen.get("leaf_instances", False)))
    f = tree.leaf_faces()
    probes = np.concatenate([lv.verts, lv.verts[:, f].mean(2)], axis=1)  # (L, P, 3)
    reach = exact.norm(lv.verts - lv.base[:, None], axis=2).max(1)
    drop = np.zeros(len(lv.verts), bool)
    for fu in fruits:
        shape = coarse(assets.models[fu["obj_id"]])
        cand = np.flatnonzero(exact.norm(lv.base - fu["t"], axis=1) < shape.radius + reach + margin)
        if len(cand) == 0:
            continue
        local = exact.mm(probes[cand] - fu["t"], np.asarray(fu["R"])).reshape(-1, 3)
        hit = exact.dot(local, local) <= (shape.radius + margin) ** 2
        hit[hit] = inside_hull(shape.hull_eq, local[hit], margin)
        hit = hit.reshape(len(cand), -1).any(1)
        drop[cand[hit]] = True
    return [int(i) for i in np.flatnonzero(drop)]
