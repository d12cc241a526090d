"""The seeded scene sampler: preset + :class:`SamplingInputs` + scene index -> SceneSpec (plain data).

World frame: Z up, millimetres. Poses are model->world (R, t). Camera views are OpenCV world->camera
extrinsics (R_w2c, t_w2c). Every random choice is drawn here, in a fixed order, from
``SeedSequence(job_seed, spawn_key=(scene_index,))``, so a scene depends only on the job and its index.
The order is: fruit (with their canopy branches), views, extra branches, leaves, view resampling, Cycles
seeds, lights, background. Changing it (or any draw's arguments) changes every dataset.

The spec's keys and the index-pass ids are defined in :mod:`hwangmod.scene.spec`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.bop.layout import model_name
from hwangmod.core import exact
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import camera_centre, look_at, random_rotation, rot_about, scale_intrinsics, transform
from hwangmod.core.raster import rasterize
from hwangmod.scene.assets import SceneAssets, Shape, shapes_collide
from hwangmod.scene.draws import count, pick, scene_rng, stream_rng, uniform
from hwangmod.scene.fruit import FruitKinds
from hwangmod.scene.lights import sample_lights
from hwangmod.scene.spec import SPEC_VERSION, SamplingInputs, SceneSpec, posed_meshes

FRUIT_TRIES = 60  # poses tried per fruit before it is left out
OCCLUDER_TRIES = 30  # poses tried per extra branch / leaf before it is left out
CLUSTER_Z_SQUASH = 0.4  # cluster centres: vertical extent of the region relative to the horizontal
CLUSTER_FRUIT_Z_SQUASH = 0.6  # fruit offsets in a cluster: vertical spread relative to the horizontal
CLUSTER_BRANCH_ABOVE_MM = 55.0  # the cluster's branch passes this far above the cluster centre
CLUSTER_FRUIT_BELOW_MM = 30.0  # fruit hang this far below the cluster centre (on average)
CLUSTER_BRANCH_TILT_DEG = (60, 110)  # branch axis from vertical: roughly horizontal
BRANCH_MARGIN_MM = 1.0  # extra branches keep this clearance from everything placed
LEAF_MARGIN_MM = 0.5  # leaves keep this clearance from fruit and branches (not from other leaves)
LEAF_ANCHOR_FRACTION = (0.25, 0.7)  # a "between" leaf sits this fraction of the way from a fruit to a camera
LEAF_LENS_CLEARANCE_MM = 90.0  # ... but no closer than this to the camera centre
VIEW_AT_FRUIT_P = 0.5  # probability that a view looks at one fruit (else at the centroid)
VISIBILITY_DOWNSCALE = 4  # the visible-fruit check renders at 1/4 of the image size (1/16 of the pixels)
LENS_CLEARANCE_MM = 60.0  # no surface closer than this to a camera centre
LENS_SPHERE_SLACK_MM = 20.0  # occluders whose bounding sphere is this close to the eye are tested per vertex
DOME_MARGIN_MM = 250.0  # the background dome lies at least this far beyond the farthest camera
NOISE_SCALE = (2.0, 12.0)  # background texture frequency
CYCLES_SEED_MAX = 2**31 - 1  # Cycles' seed is an int32
BACKGROUND_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def _stem_up(rng, tilt_deg: float) -> np.ndarray:
    """Hanging fruit: stem (+Z of the model) up, tilted up to tilt_deg, random yaw."""
    yaw = rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi))
    axis = np.array([exact.cos(a := rng.uniform(0, 2 * np.pi)), exact.sin(a), 0.0])
    return exact.mm(rot_about(axis, exact.radians(rng.uniform(0, tilt_deg))), yaw)


class _Placed:
    def __init__(self):
        self.items = []  # (shape, R, t, scale)

    def collides(self, shape, R, t, s, margin, both=True, solids_only=False):
        """Against every placed item, or (solids_only) only fruit and branches: leaves may overlap leaves."""
        return any(shapes_collide(shape, R, t, s, o, Ro, to, so, margin, both) for o, Ro, to, so in self.items
                   if not (solids_only and o.name.startswith("leaf")))

    def add(self, shape, R, t, s):
        self.items.append((shape, R, t, s))


def sample_scene(preset: dict, inputs: SamplingInputs, assets: SceneAssets, scene_index: int) -> SceneSpec:
    """Sample scene ``scene_index`` of a job (see :class:`SamplingInputs`) with a scene preset."""
    if preset["scene"]["layout"] == "orchard":
        from hwangmod.scene.orchard import sample_orchard

        return sample_orchard(preset, inputs, assets, scene_index)
    rng = scene_rng(inputs.seed, scene_index)
    seq = inputs.sequence
    placed = _Placed()
    fruits, branches = place_fruit(rng, preset, assets, placed, scene_index, inputs.seed)
    centroid = np.mean([f["t"] for f in fruits], axis=0)
    if seq:
        views = trajectory_views(rng, seq, centroid, inputs.views)
    else:
        views = [_sample_view(rng, preset, fruits, centroid) for _ in range(inputs.views)]
    if preset["scene"]["layout"] != "canopy":
        branches += place_branches(rng, preset, assets, placed, centroid)
    occluders = branches + place_leaves(rng, preset["leaves"], assets, placed, fruits, views, centroid)
    if not seq:  # sequence frames are kept as they are
        resample_hidden_views(rng, preset, inputs, assets, fruits, occluders, views, centroid, scene_index)
    out = finish_scene(rng, preset, inputs, scene_index, fruits, occluders, views, centroid)
    if seq:
        out["sequence"] = {"trajectory": seq["trajectory"], "frames": len(views)}
    return out


def finish_scene(rng, preset: dict, inputs: SamplingInputs, scene_index: int, fruits, occluders, views,
                 centroid) -> SceneSpec:
    """The last draws of every layout — each view's Cycles seed, the lights, the background — and the
    SceneSpec of the placed fruit, occluders and views (``centroid``: mm, world, the lights' and dome's centre)."""
    for v in views:
        v["cycles_seed"] = int(rng.integers(0, CYCLES_SEED_MAX))
    lights = sample_lights(rng, preset["lights"], centroid, stream_rng(inputs.seed, scene_index, "sky"))
    return {
        "version": SPEC_VERSION,
        "scene_index": int(scene_index),
        "job_seed": int(inputs.seed),
        "preset": preset["scene"]["name"],
        "image": {"width": inputs.width, "height": inputs.height, "K": np.array(inputs.K, float)},
        "fruits": [dict(f, model=model_name(f["obj_id"])) for f in fruits],
        "occluders": occluders,
        "lights": lights,
        "background": sample_background(rng, preset["background"], centroid, views),
        "views": views,
    }


# ---------------------------------------------------------------- fruit


def place_fruit(rng, preset: dict, assets: SceneAssets, placed: _Placed, scene_index: int,
                job_seed: int = 0) -> tuple[list, list]:
    """Fruit without interpenetration, by the preset's layout -> (fruits, canopy branches).

    volume: uniformly in a cube of ``volume_mm``; single: one fruit at the origin; canopy: clusters hanging
    below a branch each. Fruit are dicts {obj_id, R, t, appearance}; ``placed`` collects their shapes."""
    fr, lay = preset["fruit"], preset["scene"]["layout"]
    kinds = FruitKinds(fr, assets, job_seed, scene_index)
    fruits, branches = [], []

    def try_fruit(obj_id, make_pose):
        shape = assets.models[obj_id]
        for _ in range(FRUIT_TRIES):
            R, t = make_pose()
            if not placed.collides(shape, R, t, 1.0, fr["clearance_mm"]):
                placed.add(shape, R, t, 1.0)
                fruits.append({"obj_id": int(obj_id), "R": R, "t": t, "appearance": kinds.appearance(rng, obj_id)})
                return

    n_fruit = 1 if lay == "single" else max(1, count(rng, fr["count"]))
    if lay in ("volume", "single"):
        half = 0.0 if lay == "single" else fr["volume_mm"] / 2
        for _ in range(n_fruit):
            o = kinds.draw_obj_id(rng)
            orient = (lambda: random_rotation(rng)) if fr["orientation"] == "uniform" else (lambda: _stem_up(rng, fr["tilt_deg"]))
            try_fruit(o, lambda: (orient(), rng.uniform(-half, half, 3)))  # noqa: B023 (called at once)
    else:
        cl = preset["clusters"]
        for _ in range(max(1, count(rng, cl["count"]))):
            c = rng.uniform(-cl["region_mm"] / 2, cl["region_mm"] / 2, 3) * [1, 1, CLUSTER_Z_SQUASH]
            if assets.branches:
                branches.append(_cluster_branch(rng, preset["branches"], assets, placed, c))
            for _ in range(max(1, count(rng, cl["fruit_per_cluster"]))):
                o = kinds.draw_obj_id(rng)
                sp = cl["spread_mm"]
                try_fruit(o, lambda: (_stem_up(rng, fr["tilt_deg"]),  # noqa: B023
                                      c + rng.normal(0, sp / 4, 3) * [1, 1, CLUSTER_FRUIT_Z_SQUASH]  # noqa: B023
                                      - [0, 0, CLUSTER_FRUIT_BELOW_MM]))
    if not fruits:
        raise HwangmodError(f"scene {scene_index}: could not place any fruit without interpenetration")
    return fruits, branches


def _cluster_branch(rng, br: dict, assets: SceneAssets, placed: _Placed, c) -> dict:
    """A roughly horizontal branch passing just above cluster centre ``c`` (placed without a collision test)."""
    b = pick(rng, assets.branches)
    Rb = exact.mm(rot_about([0, 0, 1], rng.uniform(0, 2 * np.pi)), rot_about([1, 0, 0], exact.radians(rng.uniform(*CLUSTER_BRANCH_TILT_DEG))))
    sb = uniform(rng, br["scale"])
    tb = c + [0, 0, CLUSTER_BRANCH_ABOVE_MM] - exact.mm(Rb, [0, 0, b.mesh.vertices[:, 2].max() * sb / 2])
    placed.add(b, Rb, tb, sb)
    return _occluder("branch", b, Rb, tb, sb)


# ---------------------------------------------------------------- occluders


def _occluder(kind: str, shape: Shape, R, t, s) -> dict:
    return {"kind": kind, "mesh": shape.name, "R": R, "t": t, "scale": s}


def place_branches(rng, preset: dict, assets: SceneAssets, placed: _Placed, centroid) -> list[dict]:
    """Extra branches (volume/single layouts) at random poses in the leaf region around the centroid."""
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
                out.append(_occluder("branch", b, Rb, tb, sb))
                break
    return out


def place_leaves(rng, lv: dict, assets: SceneAssets, placed: _Placed, fruits, views, centroid) -> list[dict]:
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
                leaves.append(_occluder("leaf", shape, R, t, s))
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


def _sample_view(rng, preset, fruits, centroid) -> dict:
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
    K_small, w_small, h_small = _small_camera(inputs)
    for vi, v in enumerate(views):
        for _ in range(cam["max_tries"]):
            if _visible_fruit_px(v, fruits, occluders, assets, K_small, w_small, h_small) * VISIBILITY_DOWNSCALE**2 >= max(
                    cam["min_visible_px"], 1) and _clear_of_lens(v, fruits, occluders, assets):
                break
            views[vi] = v = _sample_view(rng, preset, fruits, centroid)
        else:
            raise HwangmodError(f"scene {scene_index}: no camera view with a visible fruit in "
                                f"{cam['max_tries']} tries (check [camera] and [leaves])")


def _small_camera(inputs: SamplingInputs, factor: int = VISIBILITY_DOWNSCALE):
    """K, width, height of the image downscaled by ``factor`` (pixel centres kept: u' = (u + 0.5) / f - 0.5)."""
    K = scale_intrinsics(inputs.K, 1.0 / factor, 1.0 / factor)
    return K, max(1, inputs.width // factor), max(1, inputs.height // factor)


def _visible_fruit_px(view, fruits, occluders, assets, K, w, h) -> int:
    meshes, ids = posed_meshes(fruits, occluders, assets, view["R_w2c"], view["t_w2c"])
    _, idx = rasterize(K, w, h, meshes, ids)
    counts = np.bincount(idx.ravel(), minlength=len(fruits) + 1)[1 : len(fruits) + 1]
    return int(counts.max()) if counts.size else 0


def _clear_of_lens(view, fruits, occluders, assets, min_mm: float = LENS_CLEARANCE_MM) -> bool:
    """No object surface closer than min_mm to the camera centre (and nothing behind the lens plane)."""
    eye = camera_centre(view)
    for f in fruits:
        if exact.norm(f["t"] - eye) < assets.models[f["obj_id"]].radius + min_mm:
            return False
    for o in occluders:
        m = assets.occluder_shape(o)
        if exact.norm(o["t"] - eye) < m.radius * o["scale"] + LENS_SPHERE_SLACK_MM:
            pts = transform(o["R"], o["t"], m.mesh.vertices * o["scale"])
            if exact.norm(pts - eye, axis=1).min() < min_mm:
                return False
    return True


# ---------------------------------------------------------------- lights and background


def sample_background(rng, bg: dict, centroid, views) -> dict:
    """The dome: kind, radius beyond every camera, palette modulation, texture scale, optional image."""
    max_eye = max(exact.norm(camera_centre(v) - centroid) for v in views)
    kind = str(rng.choice(bg["kinds"])) if bg["kinds"] else "sky"
    images = []
    if bg["image_dir"]:
        images = sorted(str(p) for p in Path(bg["image_dir"]).iterdir() if p.suffix.lower() in BACKGROUND_IMAGE_SUFFIXES)
    return {
        "kind": kind,
        "centre": centroid,
        "radius_mm": max(uniform(rng, bg["distance_mm"]), max_eye + DOME_MARGIN_MM),
        "color_a": rng.uniform(0, 1, 3),
        "color_b": rng.uniform(0, 1, 3),
        "noise_scale": float(rng.uniform(*NOISE_SCALE)),
        "image": pick(rng, images) if images else "",
    }
