"""Fruit kinds: the ``[fruit]`` preset section, which model (class) each fruit is, and its peel appearance.

Lengths in mm, angles in degrees; hue shifts are fractions of the hue circle.
"""

from __future__ import annotations

import numpy as np

from hwangmod.classes import NAME_TO_OBJ_ID
from hwangmod.config import Field as F
from hwangmod.config import non_negative, positive, unit_interval
from hwangmod.scene.draws import count_check, uniform

BUMP_STRENGTH = (0.05, 0.3)  # peel bump strength range


def _classes(v):
    bad = [c for c in v if c not in NAME_TO_OBJ_ID]
    return f"unknown class {bad[0]!r} (known: {', '.join(NAME_TO_OBJ_ID)})" if bad else None


SCHEMA = {
    "classes": F("list", ["ripe", "unripe"], _classes),
    "class_weights": F("floats", [1.0, 1.0], non_negative),
    "count": F("range", [4, 10], count_check),
    "volume_mm": F(float, 300.0, positive),
    "orientation": F("choice", "uniform", choices=("uniform", "stem_up")),
    "tilt_deg": F(float, 25.0, non_negative),
    "clearance_mm": F(float, 0.5, non_negative),
    "hue_jitter": F(float, 0.03, unit_interval),
    "value_jitter": F(float, 0.12, unit_interval),
    "roughness": F("range", [0.3, 0.55], unit_interval),
}


class FruitKinds:
    """The preset's fruit classes and their weights: :meth:`draw_obj_id` picks a fruit's model, then
    :meth:`appearance` its peel, both from the scene's main generator. ``job_seed`` and ``scene_index`` are
    there for draws on the scene's own ``fruit_variety`` stream (:func:`hwangmod.scene.draws.stream_rng`)."""

    def __init__(self, fr: dict, assets, job_seed: int = 0, scene_index: int = 0):
        self.fr = fr
        self.obj_ids = [NAME_TO_OBJ_ID[c] for c in fr["classes"]]
        w = np.resize(np.asarray(fr["class_weights"], float), len(self.obj_ids))
        self.weights = w / w.sum() if w.sum() > 0 else np.full(len(self.obj_ids), 1 / len(self.obj_ids))

    def draw_obj_id(self, rng) -> int:
        """The next fruit's obj_id (one draw from ``rng``)."""
        return int(rng.choice(self.obj_ids, p=self.weights))

    def appearance(self, rng, obj_id: int) -> dict:
        """The fruit's peel appearance (see :class:`hwangmod.scene.spec.Appearance`)."""
        fr = self.fr
        return {
            "hue_shift": float(rng.uniform(-fr["hue_jitter"], fr["hue_jitter"])),
            "value_scale": float(1.0 + rng.uniform(-fr["value_jitter"], fr["value_jitter"])),
            "roughness": uniform(rng, fr["roughness"]),
            "bump": float(rng.uniform(*BUMP_STRENGTH)),
        }
