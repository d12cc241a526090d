"""The last draws of every layout and the SceneSpec they fill: each view's Cycles seed, the lights, the
background dome. Units: mm, world frame Z up; the dome is centred on the scene's ``centroid``.

Draw order (main generator): one Cycles seed per view, the lights (:func:`hwangmod.scene.lights.sample_lights`,
their sky draws on the ``sky`` stream), then the background. Changing it changes every dataset.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.bop.layout import model_name
from hwangmod.core import exact
from hwangmod.core.geometry import camera_centre
from hwangmod.scene.draws import SEED_MAX, pick, stream_rng, uniform
from hwangmod.scene.lights import sample_lights
from hwangmod.scene.spec import SPEC_VERSION, SamplingInputs, SceneSpec

DOME_MARGIN_MM = 250.0  # the background dome lies at least this far beyond the farthest camera
NOISE_SCALE = (2.0, 12.0)  # background texture frequency
BACKGROUND_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def finish_scene(rng, preset: dict, inputs: SamplingInputs, scene_index: int, fruits, occluders, views,
                 centroid) -> SceneSpec:
    """The SceneSpec of the placed fruit, occluders and views after the last draws (``centroid``: mm, world,
    the lights' and dome's centre)."""
    for v in views:
        v["cycles_seed"] = int(rng.integers(0, SEED_MAX))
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
