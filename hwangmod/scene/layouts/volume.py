"""The ``volume`` layout: fruit uniformly in a cube of ``[fruit] volume_mm`` around the origin (mm, world
frame Z up), uniform SO(3) rotations (or stem up, ``orientation = "stem_up"``), extra branches and loose
leaves around them (:mod:`hwangmod.scene.layouts.clutter`)."""

from __future__ import annotations

from hwangmod.core.geometry import random_rotation
from hwangmod.scene.draws import count
from hwangmod.scene.fruit import stem_up
from hwangmod.scene.layouts.base import Layout
from hwangmod.scene.layouts.clutter import SECTIONS, sample_clutter


def scatter(rng, fr: dict, placer, n: int, half: float) -> None:
    """``n`` fruit at uniform positions in [-half, half]^3 (mm), oriented by ``fr["orientation"]``."""
    for _ in range(n):
        o = placer.kinds.draw_obj_id(rng)
        orient = (lambda: random_rotation(rng)) if fr["orientation"] == "uniform" else (lambda: stem_up(rng, fr["tilt_deg"]))
        placer.put(o, lambda: (orient(), rng.uniform(-half, half, 3)))  # noqa: B023 (called at once)


def place_fruit(rng, preset: dict, assets, placer) -> list:
    fr = preset["fruit"]
    scatter(rng, fr, placer, max(1, count(rng, fr["count"])), fr["volume_mm"] / 2)
    return []


def sample(preset: dict, inputs, assets, scene_index: int):
    return sample_clutter(preset, inputs, assets, scene_index, place_fruit, extra_branches=True)


LAYOUT = Layout("volume", "fruit uniformly in a cube, uniform rotations, among leaves and branches", sample,
                dict(SECTIONS))
