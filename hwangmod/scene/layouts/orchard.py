"""The ``orchard`` layout: a procedural citrus tree with fruit hanging from its twigs, neighbour trees, ground, sky.

World frame: mm, Z up, the ground at z ~ 0. The tree stands at the origin; its row runs along world X, the
alley the robot drives in is on the -Y side (so cameras look roughly along +Y into the canopy), the next row
stands at +Y (``row_spacing_mm`` away). Every draw of this layout (tree, fruit, neighbours, ground, views)
comes from the scene's ``tree`` stream (:func:`hwangmod.scene.draws.stream_rng`); lights, Cycles seeds and the
background are drawn from the scene's main generator exactly as in the other layouts.

Planting (``[orchard] planting``): "spaced" (the default) keeps four cheaper neighbours at least
:data:`NEIGHBOUR_GAP_MM` from the crown; "hedgerow" plants a continuous row, crowns overlapping, and three
trees across the alley (:func:`_hedgerow`); fruit of the main tree stay clear of every neighbour's wood and
neighbours drop the leaves that would touch a fruit. ``[tree] lai`` > 0 sets the canopy density as leaf area
index (one-sided leaf area over the crown's ground area) instead of ``leaf_density``; ``[tree]
leaf_instances`` lets Cycles instance the leaves (:func:`hwangmod.scene.tree.leaf_instances`).

Fruit hang from twig tips (:mod:`hwangmod.scene.layouts.orchard_fruit`). The preset's ``[fruit] count`` is
not used here: the number of fruit is clusters x fruit per cluster (those that fit). Sections: ``[tree]``
(:data:`TREE_SCHEMA`) and ``[orchard]`` (:data:`ORCHARD_SCHEMA`).

A job with ``[sequence]`` gets one static scene and a moving camera instead of independent views: the alley
drive (``trajectory = "row"``) or the approach to a ripe fruit (``"approach"``, optionally after
``[orchard] drive_frames`` along the alley), :mod:`hwangmod.scene.layouts.orchard_paths`; ``[orchard]
alley_speed_mm_s`` and ``frame_rate_hz`` set the robot's pace. Their draws follow every other draw of the
``tree`` stream, so scenes without ``[sequence]`` are unchanged.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.errors import HwangmodError, SpecError
from hwangmod.core.geometry import look_at, rot_about
from hwangmod.scene import tree
from hwangmod.scene.draws import SEED_MAX, count, count_check, pick, scene_rng, stream_rng, uniform
from hwangmod.scene.finish import finish_scene
from hwangmod.scene.fruit import FruitKinds
from hwangmod.scene.layouts.base import Layout
from hwangmod.scene.layouts.orchard_fruit import clear_of_neighbour, hang_fruit, leaf_hits, leaves_touching_fruit, union_of_hits
from hwangmod.scene.layouts.orchard_paths import CAMERA_MIN_HEIGHT_MM, alley_views, approach_views
from hwangmod.scene.spec import SamplingInputs, SceneSpec
from hwangmod.scene.views import small_camera, view_ok

NEIGHBOUR_GAP_MM = 300.0  # at least this gap between the crowns of the tree and its neighbours
ALLEY_MIN_MM = 1500.0  # at least this alley between the crowns of two rows
CROWN_EYE_SCALE = 0.9  # cameras start outside the crown ellipsoid shrunk by this factor
LEAF_AREA_SHAPE = 0.72  # a leaf's area / (length x width): measured on tree._leaf_local's blades and petioles
LEAVES_PER_NODE = 2.0  # a leaf node carries 1-3 leaves (tree._leaves)
HEDGEROW = ((-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1))  # neighbours (x in tree spacings, y in rows)
HEDGEROW_OVERLAP = 0.9  # hedgerow: trunks at most this x the sum of the two crown radii apart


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
    "leaf_instances": F(bool, False),  # leaves as instances of a few blade shapes (Cycles instances them)
    "lai": F(float, 0.0, _between(0.0, 12.0)),  # > 0: leaf area index over the crown's ground area (m²/m²)
}

ORCHARD_SCHEMA = {
    "clusters": F("range", [3, 7], _whole_between(1, 400)),
    "fruit_per_cluster": F("range", [1, 3], _whole_between(1, 10)),
    "peduncle_mm": F("range", [15.0, 35.0], _between(3.0, 150.0)),
    "sway_deg": F(float, 15.0, _between(0.0, 60.0)),
    "neighbours": F(bool, True),
    "neighbour_lod": F(float, 0.35, _between(0.05, 1.0)),
    "tree_spacing_mm": F("range", [3800.0, 4600.0], _between(1000.0, 20000.0)),
    "row_spacing_mm": F("range", [5500.0, 6500.0], _between(2000.0, 20000.0)),
    "ground_cell_mm": F(float, 400.0, _between(50.0, 2000.0)),
    "view_azimuth_deg": F(float, 55.0, _between(0.0, 180.0)),
    "planting": F("choice", "spaced", choices=("spaced", "hedgerow")),
    "inner_fraction": F(float, 0.0, _between(0.0, 1.0)),  # share of fruit clusters started inside the crown
    "near_tips": F(int, 8, _between(1, 200)),  # a cluster's fruit hang from this many tips nearest its first
    "fruit_tries": F(int, 25, _between(1, 200)),  # tips / poses tried per fruit before it is left out
    # [sequence] jobs only (hwangmod.scene.layouts.orchard_paths): the robot's pace along the alley
    "alley_speed_mm_s": F("range", [200.0, 500.0], _between(1.0, 5000.0)),
    "frame_rate_hz": F(float, 15.0, _between(0.1, 1000.0)),
    "drive_frames": F(int, 0, _between(0, 10000)),  # approach: frames driven along the alley first
}


def check_preset(p: dict, path) -> None:
    """Cross-field checks of the [tree] section (SpecError naming the key)."""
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


def _nodes_for_lai(seed: int, params: dict, lai: float) -> float:
    """Leaf nodes per twig segment that give leaf area index ``lai``: one-sided leaf area (mean leaf
    :data:`LEAF_AREA_SHAPE` x length x width, mm²) over the crown ellipsoid's ground area (pi r_x r_y)."""
    sk = tree.skeleton(seed, params)
    L = sum(params["leaf_length_mm"]) / 2
    area = LEAF_AREA_SHAPE * L * L * sum(params["leaf_width_ratio"]) / 2
    n_leaves = lai * np.pi * sk.radii[0] * sk.radii[1] / area
    return float(n_leaves / (LEAVES_PER_NODE * max(len(sk.twigs), 1)))


def _crown_radius(params: dict) -> float:
    return (params["height_mm"] - params["trunk_height_mm"]) / 2 * 1.08 * max(params["crown_ratio"], 1.0)


def _tree_gen(rng, t: dict, lod: float) -> dict:
    g = {"kind": "citrus_tree", "version": tree.TREE_VERSION, "seed": int(rng.integers(SEED_MAX)),
         "params": tree_params(rng, t), "lod": float(lod), "peduncles": [], "drop_leaves": []}
    if t.get("lai", 0.0) > 0:
        g["params"]["leaf_nodes_per_twig_segment"] = _nodes_for_lai(g["seed"], g["params"], t["lai"])
    if t.get("leaf_instances"):  # absent otherwise: the generators (and bytes) of earlier datasets stay
        g["leaf_instances"] = True
    return g


def _occluder(kind: str, gen: dict, part: str | None, R, t, label: str) -> dict:
    g = dict(gen, part=part) if part else dict(gen)
    return {"kind": kind, "mesh": label, "R": np.asarray(R, float), "t": np.asarray(t, float), "scale": 1.0,
            "generator": g}


def sample_orchard(preset: dict, inputs: SamplingInputs, assets, scene_index: int) -> SceneSpec:
    """Sample orchard scene ``scene_index`` (see the module docstring)."""
    rng = scene_rng(inputs.seed, scene_index)
    trng = stream_rng(inputs.seed, scene_index, "tree")
    orc = preset["orchard"]
    gen = _tree_gen(trng, preset["tree"], 1.0)
    kinds = FruitKinds(preset["fruit"], assets, inputs.seed, scene_index)
    fruits, peduncles = hang_fruit(trng, preset, assets, kinds, gen)
    if not fruits:
        raise HwangmodError(f"scene {scene_index}: could not hang any fruit on the tree without interpenetration")
    gen["peduncles"] = peduncles
    hits = leaf_hits(gen, fruits, assets)
    gen["drop_leaves"] = union_of_hits(hits)
    tag = f"s{scene_index}_{gen['seed']}"
    occluders = [_occluder("tree_wood", gen, "wood", np.eye(3), np.zeros(3), f"tree_{tag}_wood"),
                 _occluder("tree_leaves", gen, "leaves", np.eye(3), np.zeros(3), f"tree_{tag}_leaves")]
    r_main = _crown_radius(gen["params"])
    spacing, row = uniform(trng, orc["tree_spacing_mm"]), uniform(trng, orc["row_spacing_mm"])
    if orc["neighbours"] and orc["planting"] == "hedgerow":
        fruits, occluders = _hedgerow(trng, preset, assets, gen, fruits, hits, occluders, tag, spacing, row, r_main)
    elif orc["neighbours"]:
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
    ground = {"kind": "ground", "seed": int(trng.integers(SEED_MAX)),
              "extent_mm": [-half_x, half_x, -row - 2000.0, row + 2500.0],
              "cell_mm": float(orc["ground_cell_mm"]), "relief_mm": 30.0}
    occluders.append(_occluder("ground", ground, None, np.eye(3), np.zeros(3), f"ground_{tag}"))
    seq = inputs.sequence
    if seq:
        views = _sequence_views(trng, preset, inputs, assets, kinds, fruits, occluders, scene_index)
    else:
        views = orchard_views(trng, preset, inputs, assets, fruits, occluders, gen, scene_index)
    centroid = np.mean([f["t"] for f in fruits], axis=0)
    out = finish_scene(rng, preset, inputs, scene_index, fruits, occluders, views, centroid)
    if seq:
        out["sequence"] = {"trajectory": seq["trajectory"], "frames": len(views)}
    return out


def _sequence_views(trng, preset, inputs, assets, kinds, fruits, occluders, scene_index) -> list[dict]:
    """The frames of a ``[sequence]`` job (:mod:`hwangmod.scene.layouts.orchard_paths`)."""
    seq, orc = inputs.sequence, preset["orchard"]
    if seq["trajectory"] == "row":
        return alley_views(trng, seq, orc, fruits, occluders, assets, inputs.views)
    ripe = set(kinds.classes.obj_ids_of("ripe")) if "ripe" in kinds.names else set()
    return approach_views(trng, seq, orc, preset["camera"], inputs, assets, fruits, occluders, ripe,
                          inputs.views, scene_index)


def _hedgerow(trng, preset, assets, gen, fruits, hits, occluders, tag, spacing, row, r_main):
    """Neighbours planted as a continuous row (``tree_spacing_mm`` apart along X, but at most
    :data:`HEDGEROW_OVERLAP` x the two crown radii, so the crowns overlap) and the
    next row across the alley (+Y, at least :data:`ALLEY_MIN_MM` between crowns). Fruit of the main tree that
    would interpenetrate a neighbour's wood are taken off (with their peduncles), and each neighbour drops the
    leaves that would touch a fruit, as the main tree does (``hits``: the main tree's :func:`leaf_hits`, so
    its leaves are re-dropped without a second test). -> (fruits, occluders)."""
    orc = preset["orchard"]
    nbs = []
    for k, (fx, fy) in enumerate(HEDGEROW):
        ng = _tree_gen(trng, preset["tree"], orc["neighbour_lod"])
        r_nb = _crown_radius(ng["params"])
        y = max(row, r_main + r_nb + ALLEY_MIN_MM) if fy else 0.0
        x = min(spacing, HEDGEROW_OVERLAP * (r_main + r_nb))  # crowns always overlap
        pos = np.array([fx * x + trng.normal(0, 50), fy * y + trng.normal(0, 50), 0.0])
        nbs.append((k, ng, rot_about([0, 0, 1], trng.uniform(0, 2 * np.pi)), pos))
    keep = np.ones(len(fruits), bool)
    for _, ng, Rn, pos in nbs:
        keep &= clear_of_neighbour(fruits, assets, ng, Rn, pos)
    if not keep.any():
        raise HwangmodError("no fruit clear of the neighbour trees (check [orchard] tree_spacing_mm)")
    if not keep.all():  # the main tree regrows without the dropped fruits' peduncles; leaves re-dropped
        fruits = [f for f, k in zip(fruits, keep) if k]
        gen["peduncles"] = [p for p, k in zip(gen["peduncles"], keep) if k]
        gen["drop_leaves"] = union_of_hits([h for h, k in zip(hits, keep) if k])
        occluders = [dict(o, generator=dict(gen, part=o["generator"]["part"])) for o in occluders]
    for k, ng, Rn, pos in nbs:
        ng["drop_leaves"] = leaves_touching_fruit(ng, fruits, assets, pose=(Rn, pos))
        label = f"neighbour{k}_{tag}"
        occluders += [_occluder("neighbour_wood", ng, "wood", Rn, pos, label + "_wood"),
                      _occluder("neighbour_leaves", ng, "leaves", Rn, pos, label + "_leaves")]
    return fruits, occluders


# ---------------------------------------------------------------- views


def orchard_views(rng, preset, inputs, assets, fruits, occluders, gen, scene_index) -> list[dict]:
    """Cameras in the alley (-Y side), ``camera.distance_mm`` from a target fruit, looking at it; each
    view must see a fruit (``camera.min_visible_px``) and have nothing at the lens, else it is redrawn."""
    cam, orc = preset["camera"], preset["orchard"]
    sk = tree.skeleton(gen["seed"], gen["params"])
    small = small_camera(inputs)
    views = []
    for _ in range(inputs.views):
        for _ in range(cam["max_tries"]):
            v = _orchard_view(rng, cam, orc, fruits, sk, gen["params"]["height_mm"])
            if v is None:
                continue
            if view_ok(v, cam, small, fruits, occluders, assets):
                views.append(v)
                break
        else:
            raise HwangmodError(f"scene {scene_index}: no camera view with a visible fruit in "
                                f"{cam['max_tries']} tries (check [camera] and [orchard])")
    return views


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


LAYOUT = Layout("orchard", "a procedural citrus tree with fruit on its twigs, neighbour trees, ground and sky",
                sample_orchard, {"tree": TREE_SCHEMA, "orchard": ORCHARD_SCHEMA}, check_preset)
