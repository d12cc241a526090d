"""A drop-in for the published SORT (abewley/sort): ``from hwangmod.track.sort_compat import Sort`` in place
of ``from sort import Sort``.

``Sort(max_age=1, min_hits=3, iou_threshold=0.3).update(dets)`` takes ``dets`` as upstream does, an
``(N, 5)`` array ``[x1, y1, x2, y2, score]`` px (or ``np.empty((0, 5))`` for a frame without detections;
columns after the fourth are ignored, as upstream ignores them), and returns an ``(M, 5)`` float array
``[x1, y1, x2, y2, id]``: the confirmed tracks updated in this frame, newest track first, boxes the
filter's posterior state, exactly as upstream orders and computes them.

Ids are numbered as upstream numbers them: a counter shared by every ``Sort`` in the process
(:attr:`KalmanBoxTracker.count`, upstream's class attribute of the same name), so a second ``Sort`` goes on
where the first stopped, and ``KalmanBoxTracker.count = 0`` restarts it, as with upstream. The output id is
the counter's value at the track's birth plus one.

A thin layer over :class:`hwangmod.track.sort.Sort` (all tracks in arrays, same arithmetic): what is
different from upstream is the speed, and that a wrong shape (a 1-D array, fewer than 4 columns, a 3-D
array) raises :class:`hwangmod.track.sort.TrackInputError` (a ``ValueError``) naming the shape instead of
failing deep inside or, as the array tracker's old ``reshape(-1, 4)`` did, turning ``(N, 5)`` rows into
wrong boxes. Boxes px, continuous coordinates.
"""

from __future__ import annotations

import numpy as np

from hwangmod.track.sort import Sort as _Sort
from hwangmod.track.sort import TrackInputError

__all__ = ["KalmanBoxTracker", "Sort"]


class KalmanBoxTracker:
    """Upstream's class-wide tracker counter (only ``count``: the per-track objects live in arrays)."""

    count = 0


class Sort:
    """``Sort(max_age=1, min_hits=3, iou_threshold=0.3).update(dets (N, 5)) -> (M, 5) [x1, y1, x2, y2, id]``."""

    def __init__(self, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3, **kernel):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.tracker = _Sort(max_age, min_hits, iou_threshold, **kernel)

    @property
    def frame_count(self) -> int:
        return self.tracker.frame_count

    def update(self, dets=np.empty((0, 5))) -> np.ndarray:
        d = np.asarray(dets, float)
        if d.ndim != 2 or d.shape[1] < 4:
            if d.size:
                raise TrackInputError(f"Sort.update: dets has shape {d.shape}, expected (N, 5) [x1, y1, x2, y2, score]"
                                      " (or np.empty((0, 5)))")
            d = np.empty((0, 5))
        tr = self.tracker
        tr._next_id = KalmanBoxTracker.count + 1
        res = tr.update(d[:, :4])
        KalmanBoxTracker.count = tr._next_id - 1
        out = np.empty((len(res), 5))
        out[:, :4] = res.boxes
        out[:, 4] = res.ids
        return out
