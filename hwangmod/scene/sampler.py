"""The seeded scene sampler: preset + :class:`SamplingInputs` + scene index -> SceneSpec (plain data).

It only dispatches: the preset's ``scene.layout`` names a layout of :mod:`hwangmod.scene.layouts` (volume,
canopy, single, orchard), whose sampler draws every random choice from the scene's generators
(:mod:`hwangmod.scene.draws`), in that layout's fixed order. World frame: Z up, millimetres; the spec's keys
and the index-pass ids are defined in :mod:`hwangmod.scene.spec`.
"""

from __future__ import annotations

from hwangmod.scene import layouts
from hwangmod.scene.assets import SceneAssets
from hwangmod.scene.spec import SamplingInputs, SceneSpec


def sample_scene(preset: dict, inputs: SamplingInputs, assets: SceneAssets, scene_index: int) -> SceneSpec:
    """Sample scene ``scene_index`` of a job (see :class:`SamplingInputs`) with a scene preset."""
    return layouts.get(preset["scene"]["layout"]).sample(preset, inputs, assets, scene_index)
