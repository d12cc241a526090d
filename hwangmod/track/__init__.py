"""Tracking and harvest logic: SORT (:mod:`hwangmod.track.sort`), harvest order and mode switching
(:mod:`hwangmod.track.harvest`), running both over a split with MOT files and drawing
(:mod:`hwangmod.track.run`), the ``hwangmod track`` command (:mod:`hwangmod.track.cli`), and the per-track
reference SORT that the tests hold the vectorised one to (:mod:`hwangmod.track.reference`).

Boxes are [x1, y1, x2, y2] px (:mod:`hwangmod.boxes`), translations camera-frame mm. May import numpy,
scipy, hwangmod.boxes, hwangmod.classes, hwangmod.bop and hwangmod.evaluate (ground truth, MOT files);
evaluate never imports track.
"""

from hwangmod.lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    "HarvestPlanner": "harvest", "plan_frame": "harvest",
    "Sort": "sort", "Tracks": "sort",
})
