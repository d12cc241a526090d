"""What a scene layout is: a name, its sampler and the preset sections (schema) it reads.

A layout's sampler turns (preset, :class:`hwangmod.scene.spec.SamplingInputs`, assets, scene index) into a
SceneSpec (mm, world frame Z up, see :mod:`hwangmod.scene.spec`); its ``sections`` are
``{section: {key: Field}}`` tables merged into the preset schema (:mod:`hwangmod.scene.presets`), and its
``check`` (optional) applies cross-key rules to a validated preset, raising a SpecError naming the key.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Layout:
    name: str
    description: str
    sample: Callable  # (preset, inputs, assets, scene_index) -> SceneSpec
    sections: dict = field(default_factory=dict)  # {section: {key: Field}}
    check: Callable | None = None  # (preset, path) -> None, SpecError on a bad value
