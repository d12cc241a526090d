"""The ``single`` layout: one fruit at the origin (mm, world frame Z up), oriented as in ``volume``, with
extra branches and loose leaves around it (:mod:`hwangmod.scene.layouts.clutter`)."""

from __future__ import annotations

from hwangmod.scene.layouts.base import Layout
from hwangmod.scene.layouts.clutter import SECTIONS, sample_clutter
from hwangmod.scene.layouts.volume import scatter


def place_fruit(rng, preset: dict, assets, placer) -> list:
    scatter(rng, preset["fruit"], placer, 1, 0.0)
    return []


def sample(preset: dict, inputs, assets, scene_index: int):
    return sample_clutter(preset, inputs, assets, scene_index, place_fruit, extra_branches=True)


LAYOUT = Layout("single", "one fruit at the origin among leaves and branches", sample, dict(SECTIONS))
