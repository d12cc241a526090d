"""Evaluation: pose errors (ADD, ADD-S, MSSD, MSPD, VSD, re, te, proj), BOP19 average recall, the paper's
accuracy tables, the stem-axis and translation error summaries, ripeness confusion, tracking metrics and the
tracking files (:mod:`hwangmod.evaluate.mot`), detection on real photos with COCO boxes
(:mod:`hwangmod.evaluate.real`: pycocotools and OpenCV, imported when used), and the ``hwangmod eval``
command (:mod:`hwangmod.evaluate.cli`).

Units: poses in mm (R 3x3, t (3,)), K in pixels, errors in mm / degrees / pixels, boxes [x1, y1, x2, y2] px
(:mod:`hwangmod.core.boxes`). The pose-error definitions follow the BOP toolkit's ``pose_error.py``; see
docs/evaluate.md. May import numpy, scipy, hwangmod.core.boxes / geometry / raster / classes / errors and
hwangmod.bop; never hwangmod.track (track imports evaluate) nor torch.
"""

from hwangmod.core.lazy import lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, {
    **dict.fromkeys(("add", "adi", "mspd", "mssd", "proj", "re", "te", "vsd"), "pose_error"),
    "load_results": "results", "save_results": "results",
})
