"""Scene layouts, registered by name: ``volume``, ``canopy``, ``single``, ``orchard``.

Each layout is one module here with its sampler and the preset sections it reads (a
:class:`~hwangmod.scene.layouts.base.Layout` named ``LAYOUT``); ``clutter`` holds the fruit-among-loose-leaves
pipeline that volume, canopy and single share. A new layout is a new module plus one entry in
:data:`LAYOUTS`. :func:`hwangmod.scene.sampler.sample_scene` dispatches on the preset's ``scene.layout``.
"""

from __future__ import annotations

from hwangmod.scene.layouts import canopy, orchard, single, volume
from hwangmod.scene.layouts.base import Layout

LAYOUTS: dict[str, Layout] = {m.LAYOUT.name: m.LAYOUT for m in (volume, canopy, single, orchard)}


def get(name: str) -> Layout:
    """The layout called ``name`` (a preset's ``scene.layout``, already checked against :data:`LAYOUTS`)."""
    return LAYOUTS[name]


def sections() -> dict:
    """Every layout's preset sections, ``{section: {key: Field}}``, in registry order (shared ones once)."""
    out: dict = {}
    for lay in LAYOUTS.values():
        for name, fields in lay.sections.items():
            out.setdefault(name, fields)
    return out


def check(preset: dict, path) -> None:
    """Every layout's cross-key rules (every preset carries every section, with defaults)."""
    for lay in LAYOUTS.values():
        if lay.check is not None:
            lay.check(preset, path)
