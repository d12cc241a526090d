"""Camera trajectories of orchard sequences: what a harvesting robot drives (mm, world frame Z up, seconds).

The orchard's row runs along world X and the alley is on its -Y side (:mod:`hwangmod.scene.layouts.orchard`);
the world is static across a sequence (one scene, a moving camera), so every fruit keeps its gt_id in every
frame. The job's ``[sequence]`` picks the trajectory, the preset's ``[orchard]`` the robot's pace:

* ``row`` (the alley drive): the camera drives along +X, ``start_mm`` (in y) from the row's face (the
  nearest leaf or twig of the main tree's row within the drive's x span, :func:`crown_face_y`), at the
  height of the fruit centroid, looking across the alley into the hedgerow (+Y), pitched down by
  ``elevation_deg``; ``[orchard] alley_speed_mm_s`` (drawn per scene) / ``frame_rate_hz`` is the step
  between frames, and the drive is centred on the main tree (the job's ``length_mm`` is not used).
* ``approach``: a ripe fruit (class "ripe") facing the alley is chosen, and the camera moves in a straight
  line towards it from ``start_mm`` to ``end_mm`` (fruit centre to camera centre), at ``elevation_deg``
  and a bearing within :data:`APPROACH_AZIMUTH_DEG` of -Y, always looking at the fruit. With ``[orchard]
  drive_frames`` = k > 0 the first k frames drive along the alley (+X, ``alley_speed_mm_s``) up to the
  approach's first camera centre, looking the way it looks, and the remaining frames approach.

A candidate approach is kept when, on the sampler's small camera (:func:`hwangmod.scene.views.view_ok`),
its last frame sees the chosen fruit and nothing is at the lens, and its first frame sees some fruit; else
another fruit and bearing are drawn, up to ``camera.max_tries`` times. Every draw comes from the scene's
``tree`` stream after the scene is built, so orchard scenes without ``[sequence]`` are unchanged.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import look_at
from hwangmod.scene.draws import pick, uniform
from hwangmod.scene.views import small_camera, view_ok

APPROACH_AZIMUTH_DEG = 30.0  # the approach bearing stays within this of -Y (straight out into the alley)
ROW_TREE_Y_MM = 1000.0  # trees whose trunk is within this of y = 0 stand in the main tree's row
CAMERA_MIN_HEIGHT_MM = 250.0
FACE_MARGIN_MM = 300.0  # the row's face is taken over the drive's x span widened by this on each side
ROW_KINDS = ("tree_wood", "tree_leaves", "neighbour_wood", "neighbour_leaves")


def _view(eye, target) -> dict:
    R, t = look_at(np.asarray(eye, float), np.asarray(target, float), up=(0, 0, 1))
    return {"R_w2c": R, "t_w2c": t}


def crown_face_y(occluders, assets, x_lo: float, x_hi: float) -> float:
    """World y (mm) of the row's alley-side face where the camera drives: the least y of any leaf or wood
    vertex of the trees in the main tree's row (trunk within :data:`ROW_TREE_Y_MM` of y = 0) with x in
    [x_lo - :data:`FACE_MARGIN_MM`, x_hi + :data:`FACE_MARGIN_MM`]."""
    ys = []
    for o in occluders:
        if o["kind"] in ROW_KINDS and abs(o["t"][1]) < ROW_TREE_Y_MM:
            v, R = assets.occluder_shape(o).mesh.vertices * o["scale"], np.asarray(o["R"], float)
            x, y = (v[:, 0] * R[k, 0] + v[:, 1] * R[k, 1] + v[:, 2] * R[k, 2] + o["t"][k] for k in (0, 1))
            sel = (x >= x_lo - FACE_MARGIN_MM) & (x <= x_hi + FACE_MARGIN_MM)  # elementwise: no BLAS
            if sel.any():
                ys.append(y[sel].min())
    if not ys:
        raise HwangmodError("no tree of the row in front of the alley drive (check [orchard])")
    return float(min(ys))


def alley_step_mm(rng, orc: dict) -> float:
    """Camera travel between two frames (mm): a speed drawn from ``alley_speed_mm_s`` over ``frame_rate_hz``."""
    return uniform(rng, orc["alley_speed_mm_s"]) / float(orc["frame_rate_hz"])


def alley_views(rng, seq: dict, orc: dict, fruits, occluders, assets, n: int) -> list[dict]:
    """The ``row`` trajectory (see the module docstring): n frames along +X, centred on x = 0."""
    step = alley_step_mm(rng, orc)
    face_y = crown_face_y(occluders, assets, -(n - 1) / 2 * step, (n - 1) / 2 * step)
    z = max(float(np.mean([f["t"][2] for f in fruits])), CAMERA_MIN_HEIGHT_MM)
    el = exact.radians(seq["elevation_deg"])
    gaze = np.array([0.0, exact.cos(el), -exact.sin(el)])
    views = []
    for i in range(n):
        eye = np.array([(i - (n - 1) / 2) * step, face_y - seq["start_mm"], z])
        views.append(_view(eye, eye + gaze))
    return views


def _approach_line(rng, seq: dict, fruit) -> tuple:
    az = exact.radians(-90.0 + rng.uniform(-APPROACH_AZIMUTH_DEG, APPROACH_AZIMUTH_DEG))
    el = exact.radians(seq["elevation_deg"])
    out = np.array([exact.cos(el) * exact.cos(az), exact.cos(el) * exact.sin(az), exact.sin(el)])
    return fruit["t"] + out * seq["start_mm"], fruit["t"] + out * seq["end_mm"]


def approach_views(rng, seq: dict, orc: dict, cam: dict, inputs, assets, fruits, occluders, ripe_ids,
                   n: int, scene_index: int) -> list[dict]:
    """The ``approach`` trajectory (see the module docstring), optionally after ``drive_frames`` of alley."""
    ripe = [f for f in fruits if f["obj_id"] in ripe_ids]
    if not ripe:
        raise HwangmodError(f"scene {scene_index}: no ripe fruit on the tree to approach (check [fruit] classes)")
    small = small_camera(inputs)
    k = min(int(orc["drive_frames"]), n - 2) if n > 2 else 0
    for _ in range(cam["max_tries"]):
        f = pick(rng, ripe)
        start, end = _approach_line(rng, seq, f)
        if min(start[2], end[2]) < CAMERA_MIN_HEIGHT_MM:
            continue
        if view_ok(_view(end, f["t"]), cam, small, [f], occluders, assets) and \
                view_ok(_view(start, f["t"]), cam, small, fruits, occluders, assets):
            break
    else:
        raise HwangmodError(f"scene {scene_index}: no approach to a ripe fruit with the fruit in view at the end in "
                            f"{cam['max_tries']} tries (check [sequence] end_mm and [camera] max_tries)")
    views = []
    if k:
        step = alley_step_mm(rng, orc)
        gaze = f["t"] - start
        for i in range(k):
            eye = start - np.array([(k - i) * step, 0.0, 0.0])
            views.append(_view(eye, eye + gaze))
    m = n - k
    for i in range(m):
        a = i / max(m - 1, 1)
        views.append(_view(start + a * (end - start), f["t"]))
    return views
