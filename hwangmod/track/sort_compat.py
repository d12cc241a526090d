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


ID_SCHEMES = ("created", "confirmed")


class Sort:
    """``Sort(max_age=1, min_hits=3, iou_threshold=0.3).update(dets (N, 5)) -> (M, 5) [x1, y1, x2, y2, id]``.

    ``ids``: "created" (the default; the published numbering since 2016, above) or "confirmed", upstream's
    later ID management, the default of its current ``sort.py``: each ``Sort`` hands out ids 1, 2, ... to
    tracks when they are first reported and frees them when they are reaped; with ``max_id_threshold``,
    past the threshold it takes the lowest free id. Giving ``max_id_threshold`` implies "confirmed".
    (Not mirrored: upstream never frees the id of a track it drops for a NaN prediction; here it is freed.)
    ``kernel`` as :class:`hwangmod.track.sort.Sort`."""

    def __init__(self, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3,
                 max_id_threshold: int | None = None, *, ids: str | None = None, kernel: str | None = None):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.ids = ids or ("created" if max_id_threshold is None else "confirmed")
        if self.ids not in ID_SCHEMES:
            raise TrackInputError(f"Sort: ids {self.ids!r} is none of {', '.join(ID_SCHEMES)}")
        self.max_id_threshold = max_id_threshold
        self.active_ids: set[int] = set()
        self.next_available_id = 1
        self._given: dict[int, int] = {}  # inner track id -> the id reported ("confirmed")
        self.tracker = _Sort(max_age, min_hits, iou_threshold, kernel=kernel)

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
        before = tr.ids.tolist() if self.ids == "confirmed" else None
        tr._next_id = KalmanBoxTracker.count + 1
        if tr._run is not None:  # the compiled frame's rows start [x1, y1, x2, y2, id]: no Tracks object needed
            tr.frame_count += 1
            out = tr._compiled_rows(d[:, :4])[:, :5].copy()
        else:
            res = tr.update(d[:, :4])
            out = np.empty((len(res), 5))
            out[:, :4] = res.boxes
            out[:, 4] = res.ids
        KalmanBoxTracker.count = tr._next_id - 1
        if before is not None:
            self._manage_ids(out, before)
        return out

    def _manage_ids(self, out: np.ndarray, before: list) -> None:
        """Replace inner ids by managed ones, in upstream's order: newest track first, each reported track
        given an id, then each reaped track's id freed."""
        inner = out[:, 4].astype(np.int64).tolist()
        reported = set(inner)
        gone = set(before) - set(self.tracker.ids.tolist())
        for i in sorted(reported | gone, reverse=True):
            if i in reported and i not in self._given:
                self._given[i] = self._take_id()
            if i in gone and i in self._given:
                self.active_ids.discard(self._given.pop(i))
        out[:, 4] = [self._given[i] for i in inner]

    def _take_id(self) -> int:
        """The next free id: counting up, or past ``max_id_threshold`` the lowest free one (1 if none is)."""
        thr, nxt = self.max_id_threshold, self.next_available_id
        while nxt in self.active_ids and (thr is None or nxt <= thr):
            nxt += 1
        if thr is not None and nxt > thr:
            nxt = next((i for i in range(1, thr + 1) if i not in self.active_ids), 1)
        self.active_ids.add(nxt)
        self.next_available_id = nxt + 1
        return nxt
