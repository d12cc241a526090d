"""Tracking and harvest logic: SORT (:mod:`hwangmod.track.sort`, with its compiled frame
:mod:`hwangmod.track.kernel` (C source ``sort_kernel.c``, package data), the packed state rows both share
(:mod:`hwangmod.track.state`) and the drop-in for the published code :mod:`hwangmod.track.sort_compat`),
harvest order and mode switching (:mod:`hwangmod.track.harvest`), running both over a split with MOT files
and drawing (:mod:`hwangmod.track.run`) and the ``hwangmod track`` command (:mod:`hwangmod.track.cli`).
The published SORT that every path is held to and the MOT15-like sequences are test oracles and bench
data, not product code: tests/sort_reference.py and tests/mot_sequences.py.

Public names: :class:`Sort`, :class:`Tracks`, :class:`TrackInputError`, :class:`HarvestPlanner`,
:func:`plan_frame` (imported on first use); the drop-in is ``hwangmod.track.sort_compat.Sort``.

Boxes are [x1, y1, x2, y2] px (:mod:`hwangmod.core.boxes`), translations camera-frame mm. May import numpy,
scipy, the standard library (ctypes and the C compiler for the kernel), hwangmod.core.boxes, hwangmod.core.classes,
hwangmod.core.errors, hwangmod.core.atomic, hwangmod.bop and hwangmod.evaluate (ground truth, MOT files); evaluate
never imports track.
"""

from hwangmod.core.lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "HarvestPlanner": "harvest", "plan_frame": "harvest",
    "Sort": "sort", "Tracks": "sort", "TrackInputError": "sort",
})
