"""The ``orchard`` layout: a procedural citrus tree with fruit hanging from its twigs, neighbour trees, ground, sky.

World frame: mm, Z up, the ground at z ~ 0. The tree stands at the origin; its row runs along world X, the
alley the robot drives in is on the -Y side (so cameras look roughly along +Y into the canopy), the next row
stands at +Y (``row_spacing_mm`` away). Every draw of this layout (tree, fruit, neighbours, ground, views)
comes from the scene's ``tree`` stream (:func:`hwangmod.scene.draws.stream_rng`); lights, Cycles seeds and the
background are drawn from the scene's main generator exactly as in the other layouts.

Fruit hang from the tips of twigs by a peduncle (a short stem, added to the tree's wood) ``peduncle_mm``
long, stem up, tilted by up to ``sway_deg`` (gravity sway), alone or in clusters on neighbouring twig tips.
A fruit is kept only if it does not interpenetrate the wood (tube probes in the fruit's convex hull, fruit
probes inside a tube), another fruit or peduncle (:func:`hwangmod.scene.assets.shapes_collide`) or the
ground; leaves whose probes (vertices and face centres) enter a fruit's hull grown by ``LEAF_FRUIT_MARGIN_MM``
are dropped (the tree generator's ``drop_leaves``). The preset's ``[fruit] count`` is not used here: the
number of fruit is clusters x fruit per cluster (those that fit).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import look_at, project_cam, rot_about
from hwangmod.core.raster import rasterize
from hwangmod.scene import tree
from hwangmod.scene.assets import inside_hull, shapes_collide
from hwangmod.scene.draws import count, count_check, pick, scene_rng, stream_rng, uniform
from hwangmod.scene.fruit import FruitKinds
from hwangmod.scene.spec import SamplingInputs, SceneSpec, posed_meshes

FRUIT_TRIES = 25  # twig tips / poses tried per fruit before it is left out
NEAR_TIPS = 8  # a cluster's fruit hang from the tips nearest its first fruit's tip
FRONT_FRACTION = 0.8  # fraction of clusters started on the alley side of the crown
PEDUNCLE_RADIUS_MM = 1.6
WOOD_MARGIN_MM = 0.5  # fruit keep this clearance from wood other than their own peduncle
LEAF_FRUIT_MARGIN_MM = 2.0
GROUND_CLEARANCE_MM = 50.0
NEIGHBOUR_GAP_MM = 300.0  # at least this gap between the crowns of the tree and its neighbours
ALLEY_MIN_MM = 1500.0  # at least this alley between the crowns of two rows
CAMERA_MIN_HEIGHT_MM = 250.0
CROWN_EYE_SCALE = 0.9  # cameras start outside the crown ellipsoid shrunk by this factor
COARSE_FACETS = 256  # hull facets kept for the fruit collision tests (see coarse)
TUBE_STEP_MM = 2.0  # spacing of the tube probe stations along a segment
CYCLES_SEED_MAX = 2**31 - 1


def _between(lo, hi):
    def check(v):
        vals = v if isinstance(v, list) else [v]
        return None if all(lo <= x <= hi for x in vals) else f"must be within [{lo}, {hi}]"
    return check


def _whole_between(lo, hi):
    def check(v):
        return count_check(v) or _between(lo, hi)(v)
    return check


TREE_SCHEMA = {
    "height_mm": F("range", [1800.0, 2800.0], _between(1000.0, 5000.0)),
    "trunk_height_mm": F("range", [300.0, 600.0], _between(100.0, 1500.0)),
    "trunk_radius_mm": F("range", [35.0, 60.0], _between(10.0, 200.0)),
    "scaffolds": F("range", [3, 5], _whole_between(2, 8)),
    "crown_ratio": F("range", [0.95, 1.15], _between(0.5, 2.0)),
    "leaf_density": F(float, 1.0, _between(0.05, 3.0)),
    "leaf_length_mm": F("range", [60.0, 110.0], _between(20.0, 250.0)),
    "leaf_width_ratio": F("range", [0.4, 0.5], _between(0.1, 1.0)),
    "petiole_mm": F("range", [10.0, 15.0], _between(2.0, 40.0)),
}

ORCHARD_SCHEMA = {
    "clusters": F("range", [3, 7], _whole_between(1, 50)),
    "fruit_per_cluster": F("range", [1, 3], _whole_between(1, 10)),
    "peduncle_mm": F("range", [15.0, 35.0], _between(3.0, 150.0)),
    "sway_deg": F(float, 15.0, _between(0.0, 60.0)),
    "neighbours": F(bool, True),
    "neighbour_lod": F(float, 0.35, _between(0.05, 1.0)),
    "tree_spacing_mm": F("range", [3800.0, 4600.0], _between(1000.0, 20000.0)),
    "row_spacing_mm": F("range", [5500.0, 6500.0], _between(2000.0, 20000.0)),
    "ground_cell_mm": F(float, 400.0, _between(50.0, 2000.0)),
    "view_azimuth_deg": F(float, 55.0, _between(0.0, 180.0)),
}


def check_preset(p: dict, path) -> None:
    """Cross-field checks of the [tree] section (SpecError naming the key)."""
    from hwangmod.core.errors import SpecError

    t = p["tree"]
    if t["trunk_height_mm"][1] >= t["height_mm"][0] / 2:
        raise SpecError(f"must stay below half the tree height (min height {t['height_mm'][0]})", path,
                        "tree.trunk_height_mm")


def tree_params(rng, t: dict) -> dict:
    """One tree's parameters (plain floats) from the preset's [tree] ranges."""
    return {
        "height_mm": uniform(rng, t["height_mm"]),
        "trunk_height_mm": uniform(rng, t["trunk_height_mm"]),
        "trunk_radius_mm": uniform(rng, t["trunk_radius_mm"]),
        "scaffolds": count(rng, t["scaffolds"]),
        "crown_ratio": uniform(rng, t["crown_ratio"]),
        "leaf_nodes_per_twig_segment": float(t["leaf_density"]),
        "leaf_length_mm": [float(x) for x in t["leaf_length_mm"]],
        "leaf_width_ratio": [float(x) for x in t["leaf_width_ratio"]],
        "petiole_mm": [float(x) for x in t["petiole_mm"]],
    }


def _crown_radius(params: dict) -> float:
    return (params["height_mm"] - params["trunk_height_mm"]) / 2 * 1.08 * max(params["crown_ratio"], 1.0)


def _tree_gen(rng, t: dict, lod: float) -> dict:
    return {"kind": "citrus_tree", "version": tree.TREE_VERSION, "seed": int(rng.integers(CYCLES_SEED_MAX)),
            "params": tree_params(rng, t), "lod": float(lod), "peduncles": [], "drop_leaves": []}


def _occluder(kind: str, gen: dict, part: str | None, R, t, label: str) -> dict:
    g = dict(gen, part=part) if part else dict(gen)
    return {"kind": kind, "mesh": label, "R": np.asarray(R, float), "t": np.asarray(t, float), "scale": 1.0,
            "generator": g}


def sample_orchard(preset: dict, inputs: SamplingInputs, assets, scene_index: int) -> SceneSpec:
    """Sample orchard scene ``scene_index`` (see the module docstring)."""
    from hwangmod.scene.sampler import finish_scene

    if inputs.sequence:
        raise HwangmodError("the orchard layout does not support [sequence] trajectories yet "
                            "(disable [sequence] or use the canopy/volume presets)")
    rng = scene_rng(inputs.seed, scene_index)
    trng = stream_rng(inputs.seed, scene_index, "tree")
    orc = preset["orchard"]
    gen = _tree_gen(trng, preset["tree"], 1.0)
    kinds = FruitKinds(preset["fruit"], assets, inputs.seed, scene_index)
    fruits, peduncles = hang_fruit(trng, preset, assets, kinds, gen)
    if not fruits:
        raise HwangmodError(f"scene {scene_index}: could not hang any fruit on the tree without interpenetration")
    gen["peduncles"] = peduncles
    gen["drop_leaves"] = leaves_touching_fruit(gen, fruits, assets)
    tag = f"s{scene_index}_{gen['seed']}"
    occluders = [_occluder("tree_wood", gen, "wood", np.eye(3), np.zeros(3), f"tree_{tag}_wood"),
                 _occluder("tree_leaves", gen, "leaves", np.eye(3), np.zeros(3), f"tree_{tag}_leaves")]
    r_main = _crown_radius(gen["params"])
    spacing, row = uniform(trng, orc["tree_spacing_mm"]), uniform(trng, orc["row_spacing_mm"])
    if orc["neighbours"]:
        for k, (fx, fy) in enumerate(((-1, 0), (1, 0), (-0.5, 1), (0.5, 1))):
            ng = _tree_gen(trng, preset["tree"], orc["neighbour_lod"])
            r_nb = _crown_radius(ng["params"])
            s = max(spacing, r_main + r_nb + NEIGHBOUR_GAP_MM)
            y = max(row, r_main + r_nb + ALLEY_MIN_MM)
            pos = np.array([fx * s + trng.normal(0, 150), fy * y + trng.normal(0, 150), 0.0])
            Rn = rot_about([0, 0, 1], trng.uniform(0, 2 * np.pi))
            label = f"neighbour{k}_{tag}"
            occluders += [_occluder("neighbour_wood", ng, "wood", Rn, pos, label + "_wood"),
                          _occluder("neighbour_leaves", ng, "leaves", Rn, pos, label + "_leaves")]
    half_x = 2.5 * max(spacing, 2 * r_main + NEIGHBOUR_GAP_MM)
    ground = {"kind": "ground", "seed": int(trng.integers(CYCLES_SEED_MAX)),
              "extent_mm": [-half_x, half_x, -row - 2000.0, row + 2500.0],
              "cell_mm": float(orc["ground_cell_mm"]), "relief_mm": 30.0}
    occluders.append(_occluder("ground", ground, None, np.eye(3), np.zeros(3), f"ground_{tag}"))
    views = orchard_views(trng, preset, inputs, assets, fruits, occluders, gen, scene_index)
    centroid = np.mean([f["t"] for f in fruits], axis=0)
    return finish_scene(rng, preset, inputs, scene_index, fruits, occluders, views, centroid)


# ---------------------------------------------------------------- fruit


def _stem_up(rng, tilt_deg: float) -> np.ndarray:
    yaw = rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi))
    axis = np.array([exact.cos(a := rng.uniform(0, 2 * np.pi)), exact.sin(a), 0.0])
    return exact.mm(rot_about(axis, exact.radians(rng.uniform(0, tilt_deg))), yaw)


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
    return bool(inside_hull(shape.hull_eq, local, margin).any())


def hang_fruit(rng, preset: dict, assets, kinds, gen: dict) -> tuple[list, list]:
    """Fruit hanging from twig tips -> (fruits, peduncles [x0, y0, z0, x1, y1, z1, r])."""
    orc, fr = preset["orchard"], preset["fruit"]
    sk = tree.skeleton(gen["seed"], gen["params"])
    tw = sk.twigs
    term = tw[~np.isin(tw, sk.parent)]
    tips = sk.p1[term]
    wood_r = np.maximum(sk.r0, sk.r1)
    front = np.flatnonzero(tips[:, 1] < -0.2 * sk.radii[1])
    fruits, peduncles, placed = [], [], []
    for _ in range(count(rng, orc["clusters"])):
        pool = front if (len(front) and rng.random() < FRONT_FRACTION) else np.arange(len(tips))
        first = tips[pick(rng, list(pool))]
        near = np.argsort(exact.norm(tips - first, axis=1))[:NEAR_TIPS]
        for _ in range(count(rng, orc["fruit_per_cluster"])):
            o = kinds.draw_obj_id(rng)
            shape = coarse(assets.models[o])
            stem = stem_point(shape)
            for _ in range(FRUIT_TRIES):
                A = tips[pick(rng, list(near))]
                R = _stem_up(rng, orc["sway_deg"])
                top = A - R[:, 2] * uniform(rng, orc["peduncle_mm"])
                t = top - exact.mm(R, stem)
                if t[2] - shape.radius < GROUND_CLEARANCE_MM:
                    continue
                if any(shapes_collide(shape, R, t, 1.0, s2, R2, t2, 1.0, fr["clearance_mm"]) for s2, R2, t2 in placed):
                    continue
                ped = np.asarray(peduncles).reshape(-1, 7)
                if fruit_hits_wood(shape, R, t, np.vstack([sk.p0, ped[:, :3]]), np.vstack([sk.p1, ped[:, 3:6]]),
                                   np.r_[wood_r, ped[:, 6]]):
                    continue
                new = (A[None], top[None], np.array([PEDUNCLE_RADIUS_MM]))
                if any(fruit_hits_wood(s2, R2, t2, *new) for s2, R2, t2 in placed):
                    continue
                placed.append((shape, R, t))
                peduncles.append([float(x) for x in (*A, *top)] + [PEDUNCLE_RADIUS_MM])
                fruits.append({"obj_id": int(o), "R": R, "t": t, "appearance": kinds.appearance(rng, o)})
                break
    return fruits, peduncles


def leaves_touching_fruit(gen: dict, fruits, assets, margin: float = LEAF_FRUIT_MARGIN_MM) -> list[int]:
    """Indices of the tree's leaves whose vertices or face centres enter a fruit's hull grown by margin."""
    lv = tree.leaves(gen["seed"], gen["params"], gen["lod"])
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


# ---------------------------------------------------------------- views


def orchard_views(rng, preset, inputs, assets, fruits, occluders, gen, scene_index) -> list[dict]:
    """Cameras in the alley (-Y side), ``camera.distance_mm`` from a target fruit, looking at it; each
    view must see a fruit (``camera.min_visible_px``) and have nothing at the lens, else it is redrawn."""
    from hwangmod.scene.sampler import VISIBILITY_DOWNSCALE, _clear_of_lens, _small_camera

    cam, orc = preset["camera"], preset["orchard"]
    sk = tree.skeleton(gen["seed"], gen["params"])
    K_small, w_small, h_small = _small_camera(inputs)
    views = []
    for _ in range(inputs.views):
        for _ in range(cam["max_tries"]):
            v = _orchard_view(rng, cam, orc, fruits, sk, gen["params"]["height_mm"])
            if v is None:
                continue
            if visible_fruit_px(v, fruits, occluders, assets, K_small, w_small, h_small) * VISIBILITY_DOWNSCALE**2 >= max(
                    cam["min_visible_px"], 1) and _clear_of_lens(v, fruits, occluders, assets):
                views.append(v)
                break
        else:
            raise HwangmodError(f"scene {scene_index}: no camera view with a visible fruit in "
                                f"{cam['max_tries']} tries (check [camera] and [orchard])")
    return views


def visible_fruit_px(view, fruits, occluders, assets, K, w, h) -> int:
    """The most pixels any one fruit shows in the view (like the sampler's check), rasterising only the
    occluder triangles that can hide a fruit: in front of the farthest fruit point and inside the image
    (both culls are exact for the fruit pixels)."""
    meshes, ids = posed_meshes(fruits, occluders, assets, view["R_w2c"], view["t_w2c"])
    n = len(fruits)
    z_far = max(m[0][:, 2].max() for m in meshes[:n])
    culled = meshes[:n]
    for v, f in meshes[n:]:
        z = v[:, 2]
        front = z > 1e-6  # the rasteriser skips any triangle with a vertex at or behind the lens
        uv = np.zeros((len(v), 2))
        uv[front] = project_cam(K, v[front])[0]
        code = ((uv[:, 0] < 0) * 1 | (uv[:, 0] > w - 1) * 2 | (uv[:, 1] < 0) * 4 | (uv[:, 1] > h - 1) * 8
                | (z >= z_far) * 16).astype(np.int8)
        out = (code[f[:, 0]] & code[f[:, 1]] & code[f[:, 2]]) != 0  # all three beyond one image edge / too far
        keep = ~out & front[f[:, 0]] & front[f[:, 1]] & front[f[:, 2]]
        culled.append((v, f[keep]))
    _, idx = rasterize(K, w, h, culled, ids)
    counts = np.bincount(idx.ravel(), minlength=n + 1)[1 : n + 1]
    return int(counts.max()) if counts.size else 0


def _orchard_view(rng, cam, orc, fruits, sk, height):
    """One candidate view, or None when its eye is inside the crown, under the ground or too high."""
    target = pick(rng, fruits)["t"]
    d = uniform(rng, cam["distance_mm"])
    el = exact.radians(uniform(rng, cam["elevation_deg"]))
    az = exact.radians(-90.0 + rng.uniform(-orc["view_azimuth_deg"], orc["view_azimuth_deg"]))
    eye = target + d * np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
    look = target + rng.normal(0, cam["look_at_jitter_mm"] / 2, 3)
    roll = exact.radians(rng.uniform(-cam["roll_deg"], cam["roll_deg"]))
    q = (eye - sk.centre) / (sk.radii * CROWN_EYE_SCALE)
    if exact.dot(q, q) < 1.0 or eye[2] < CAMERA_MIN_HEIGHT_MM or eye[2] > height + 1000.0:
        return None
    R, t = look_at(eye, look, up=(0, 0, 1), roll_rad=roll)
    return {"R_w2c": R, "t_w2c": t}
