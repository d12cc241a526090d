"""The pipeline the volume, canopy and single layouts share: fruit (placed by the layout), views, extra
branches, loose leaves, view resampling, then :func:`hwangmod.scene.finish.finish_scene`.

World frame: Z up, millimetres. Poses are model->world (R, t). Camera views are OpenCV world->camera
extrinsics (R_w2c, t_w2c). Every random choice is drawn from the scene's main generator
``SeedSequence(job_seed, spawn_key=(scene_index,))`` in a fixed order: fruit (with their canopy branches),
views, extra branches, leaves, view resampling, Cycles seeds, lights, background. Changing it (or any
draw's arguments) changes every dataset. Shapes never interpenetrate (convex-hull probes,
:func:`hwangmod.scene.assets.shapes_collide`); leaves may overlap leaves.

Preset sections read here: ``[leaves]`` and ``[branches]`` (:data:`SECTIONS`), ``[camera]``, ``[fruit]``.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.config import positive, unit_interval
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import camera_centre, look_at, random_rotation
from hwangmod.scene.assets import SceneAssets, Shape, shapes_collide
from hwangmod.scene.draws import count, count_check, pick, scene_rng, uniform
from hwangmod.scene.finish import finish_scene
from hwangmod.scene.fruit import FruitKinds
from hwangmod.scene.spec import SamplingInputs, SceneSpec
from hwangmod.scene.views import small_camera, view_ok

FRUIT_TRIES = 60  # poses tried per fruit before it is left out
OCCLUDER_TRIES = 30  # poses tried per extra branch / leaf before it is left out
BRANCH_MARGIN_MM = 1.0  # extra branches keep this clearance from everything placed
LEAF_MARGIN_MM = 0.5  # leaves keep this clearance from fruit and branches (not from other leaves)
LEAF_ANCHOR_FRACTION = (0.25, 0.7)  # a "between" leaf sits this fraction of the way from a fruit to a camera
LEAF_LENS_CLEARANCE_MM = 90.0  # ... but no closer than this to the camera centre
VIEW_AT_FRUIT_P = 0.5  # probability that a view looks at one fruit (else at the centroid)

SECTIONS = {
    "leaves": {
        "count": F("range", [8, 20], count_check),
        "scale": F("range", [0.8, 1.25], positive),
        "between_fraction": F(float, 0.3, unit_interval),
        "region_mm": F(float, 450.0, positive),
    },
    "branches": {
        "count": F("range", [0, 2], count_check),
        "scale": F("range", [0.8, 1.3], positive),
    },
}


class Placed:
    """The shapes placed so far: (shape, R, t, scale) in the world frame (mm)."""

    def __init__(self):
        self.items = []

    def collides(self, shape, R, t, s, margin, both=True, solids_only=False):
        """Against every placed item, or (solids_only) only fruit and branches: leaves may overlap leaves."""
        return any(shapes_collide(shape, R, t, s, o, Ro, to, so, margin, both) for o, Ro, to, so in self.items
                   if not (solids_only and o.name.startswith("leaf")))

    def add(self, shape, R, t, s):
        self.items.append((shape, R, t, s))


class FruitPlacer:
    """Places fruit without interpenetration: ``put(obj_id, make_pose)`` tries up to :data:`FRUIT_TRIES`
    poses ``make_pose() -> (R, t)`` and keeps the first that collides with nothing placed (``clearance_mm``)."""

    def __init__(self, rng, preset: dict, assets: SceneAssets, placed: Placed, kinds: FruitKinds):
        self.rng, self.assets, self.placed, self.kinds = rng, assets, placed, kinds
        self.clearance = preset["fruit"]["clearance_mm"]
        self.fruits: list[dict] = []

    def put(self, obj_id: int, make_pose) -> None:
        shape = self.assets.models[obj_id]
        for _ in range(FRUIT_TRIES):
            R, t = make_pose()
            if not self.placed.collides(shape, R, t, 1.0, self.clearance):
                self.placed.add(shape, R, t, 1.0)
                self.fruits.append({"obj_id": int(obj_id), "R": R, "t": t,
                                    "appearance": self.kinds.appearance(self.rng, obj_id)})
                return


def sample_clutter(preset: dict, inputs: SamplingInputs, assets: SceneAssets, scene_index: int, place_fruit,
                   extra_branches: bool) -> SceneSpec:
    """A scene of this pipeline; ``place_fruit(rng, preset, assets, placer) -> [branch occluders]`` places
    the layout's fruit with ``placer.put``; ``extra_branches`` adds ``[branches]`` at random poses."""
    rng = scene_rng(inputs.seed, scene_index)
    seq = inputs.sequence
    placed = Placed()
    placer = FruitPlacer(rng, preset, assets, placed, FruitKinds(preset["fruit"], assets, inputs.seed, scene_index))
    branches = place_fruit(rng, preset, assets, placer)
    fruits = placer.fruits
    if not fruits:
        raise HwangmodError(f"scene {scene_index}: could not place any fruit without interpenetration")
    centroid = np.mean([f["t"] for f in fruits], axis=0)
    if seq:
        views = trajectory_views(rng, seq, centroid, inputs.views)
    else:
        views = [sample_view(rng, preset, fruits, centroid) for _ in range(inputs.views)]
    if extra_branches:
        branches += place_branches(rng, preset, assets, placed, centroid)
    occluders = branches + place_leaves(rng, preset["leaves"], assets, placed, fruits, views, centroid)
    if not seq:  # sequence frames are kept as they are
        resample_hidden_views(rng, preset, inputs, assets, fruits, occluders, views, centroid, scene_index)
    out = finish_scene(rng, preset, inputs, scene_index, fruits, occluders, views, centroid)
    if seq:
        out["sequence"] = {"trajectory": seq["trajectory"], "frames": len(views)}
    return out


# ---------------------------------------------------------------- occluders


def occluder(kind: str, shape: Shape, R, t, s) -> dict:
    """The spec entry of an occluder mesh file (``shape.name``) at pose (R, t), uniform scale s."""
    return {"kind": kind, "mesh": shape.name, "R": R, "t": t, "scale": s}


def place_branches(rng, preset: dict, assets: SceneAssets, placed: Placed, centroid) -> list[dict]:
    """Extra branches at random poses in the leaf region around the centroid."""
    out = []
    if not assets.branches:
        return out
    for _ in range(count(rng, preset["branches"]["count"])):
        b = pick(rng, assets.branches)
        for _ in range(OCCLUDER_TRIES):
            Rb, sb = random_rotation(rng), uniform(rng, preset["branches"]["scale"])
            tb = centroid + rng.uniform(-1, 1, 3) * preset["leaves"]["region_mm"] / 2
            if not placed.collides(b, Rb, tb, sb, BRANCH_MARGIN_MM):
                placed.add(b, Rb, tb, sb)
                out.append(occluder("branch", b, Rb, tb, sb))
                break
    return out


def place_leaves(rng, lv: dict, assets: SceneAssets, placed: Placed, fruits, views, centroid) -> list[dict]:
    """Leaves around the centroid; a ``between_fraction`` of them on the line from a fruit to a camera."""
    leaves = []
    for _ in range(count(rng, lv["count"])):
        shape = pick(rng, assets.leaves)
        between = rng.random() < lv["between_fraction"]
        for _ in range(OCCLUDER_TRIES):
            R, s = random_rotation(rng), uniform(rng, lv["scale"])
            if between:
                v = pick(rng, views)
                f = pick(rng, fruits)["t"]
                eye = camera_centre(v)
                a = rng.uniform(*LEAF_ANCHOR_FRACTION)
                anchor = f + a * (eye - f)
                if exact.norm(anchor - eye) < LEAF_LENS_CLEARANCE_MM:
                    continue
            else:
                anchor = centroid + rng.uniform(-1, 1, 3) * lv["region_mm"] / 2
            # the leaf's blade centre (not its petiole) sits at the anchor
            t = anchor - exact.mm(R, shape.mesh.vertices.mean(0) * s)
            if not placed.collides(shape, R, t, s, LEAF_MARGIN_MM, both=False, solids_only=True):
                placed.add(shape, R, t, s)
                leaves.append(occluder("leaf", shape, R, t, s))
                break
    return leaves


# ---------------------------------------------------------------- views


def trajectory_views(rng, seq: dict, centroid, n: int) -> list[dict]:
    """Camera poses of a sequence (mm, world frame), fruit fixed in the world.

    approach: from ``start_mm`` to ``end_mm`` from the cluster centre along a random horizontal bearing at
    ``elevation_deg``, looking at the centre (crosses the harvest range when end < 300 < start);
    row: along a straight line at ``start_mm`` from the centre, ``length_mm`` long, looking perpendicular to
    the direction of travel (driving past a tree).
    """
    az = rng.uniform(0, 2 * np.pi)
    el = exact.radians(seq["elevation_deg"])
    out_dir = np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
    views = []
    for i in range(n):
        a = i / max(n - 1, 1)
        if seq["trajectory"] == "approach":
            eye = centroid + out_dir * (seq["start_mm"] + a * (seq["end_mm"] - seq["start_mm"]))
            target = centroid
        else:
            along = np.array([-exact.sin(az), exact.cos(az), 0.0])
            eye = centroid + out_dir * seq["start_mm"] + along * (a - 0.5) * seq["length_mm"]
            target = eye - out_dir
        R, t = look_at(eye, target, up=(0, 0, 1))
        views.append({"R_w2c": R, "t_w2c": t})
    return views


def sample_view(rng, preset, fruits, centroid) -> dict:
    """A view looking at a fruit (or the centroid), ``camera.distance_mm`` away, from any azimuth."""
    cam = preset["camera"]
    target = pick(rng, fruits)["t"] if rng.random() < VIEW_AT_FRUIT_P else centroid
    target = target + rng.normal(0, cam["look_at_jitter_mm"] / 2, 3)
    d = uniform(rng, cam["distance_mm"])
    el = exact.radians(uniform(rng, cam["elevation_deg"]))
    az = rng.uniform(0, 2 * np.pi)
    eye = target + d * np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
    R, t = look_at(eye, target, up=(0, 0, 1), roll_rad=exact.radians(rng.uniform(-cam["roll_deg"], cam["roll_deg"])))
    return {"R_w2c": R, "t_w2c": t}


def resample_hidden_views(rng, preset, inputs: SamplingInputs, assets, fruits, occluders, views, centroid,
                          scene_index: int) -> None:
    """Replace (in place) each view that sees too little fruit or has a surface at the lens, keeping the
    occluders; up to ``camera.max_tries`` views each."""
    cam = preset["camera"]
    small = small_camera(inputs)
    for vi, v in enumerate(views):
        for _ in range(cam["max_tries"]):
            if view_ok(v, cam, small, fruits, occluders, assets):
                break
            views[vi] = v = sample_view(rng, preset, fruits, centroid)
        else:
            raise HwangmodError(f"scene {scene_index}: no camera view with a visible fruit in "
                                f"{cam['max_tries']} tries (check [camera] and [leaves])")
