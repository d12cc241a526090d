"""SORT (Bewley et al. 2016, "Simple Online and Realtime Tracking"), vectorised over tracks.

Same algorithm and defaults as the published code: a constant-velocity Kalman filter per track on
x = [u, v, s, r, u̇, v̇, ṡ] (box centre, area, aspect ratio w/h), IoU cost, Hungarian assignment
(``scipy.optimize.linear_sum_assignment``) unless every detection and track has at most one candidate,
an IoU gate (0.3), ``max_age``, ``min_hits``, and the guard that zeroes ṡ when the predicted area would
become negative. The filter matrices are filterpy's (P0 = diag(10, 10, 10, 10, 1e4, 1e4, 1e4),
R = diag(1, 1, 10, 10), Q = diag(1, 1, 1, 1, .01, .01, 1e-4)), with its Joseph-form update.
All tracks live in packed arrays, one row per track (column layout and filter constants in
:mod:`hwangmod.track.state`; P stays block-diagonal, so the filter runs 2x2 blocks in closed form), so a
frame costs a fixed number of numpy calls instead of a Python object per track. ``kernel="c"`` (the
default where a C compiler works) runs the same frame, on the same packed rows, in one compiled function
(:mod:`hwangmod.track.kernel`, C source ``sort_kernel.c``), bit for bit.

Detections: ``(N, 4)`` boxes ``[x1, y1, x2, y2]`` (px), optional scores, classes (obj_id) and 3D
translations (camera frame, mm), which tracks keep: the class of the last detection, and the translation
through an alpha-beta filter (``t_alpha``, ``t_beta``), which smooths noise without lagging behind a
fruit the robot approaches at constant speed (an exponential average would report it too far away).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from hwangmod.core.boxes import _TINY, iou_matrix
from hwangmod.core.errors import HwangmodError
from hwangmod.track.state import (
    CLS,
    HAS_T,
    HITS,
    ID,
    N_COLS,
    N_INT,
    P0_POS,
    P0_VEL,
    PA,
    PB,
    PC,
    POS,
    QA,
    QC,
    RB,
    SCORE,
    SINCE,
    STREAK,
    TV,
    VEL,
    T,
)


def bbox_to_z(b: np.ndarray) -> np.ndarray:
    """[x1, y1, x2, y2] (N,4) -> [u, v, s, r]."""
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    z = np.empty((len(b), 4))
    z[:, 0] = b[:, 0] + w / 2.0
    z[:, 1] = b[:, 1] + h / 2.0
    z[:, 2] = w * h
    z[:, 3] = w / h
    return z


def x_to_bbox(x: np.ndarray) -> np.ndarray:
    """Kalman states (N,>=4) -> [x1, y1, x2, y2] (NaN for a degenerate state, which update() drops;
    call under ``np.errstate(invalid="ignore", divide="ignore")`` to silence its warnings)."""
    w = np.sqrt(x[:, 2] * x[:, 3])
    half = np.empty((len(x), 2))
    half[:, 0] = w
    half[:, 1] = x[:, 2] / w
    half *= 0.5
    c = x[:, 0:2]
    return np.concatenate([c - half, c + half], axis=1)


@dataclass
class Tracks:
    """One frame's output: confirmed tracks updated in this frame."""

    boxes: np.ndarray  # (K, 4) [x1, y1, x2, y2]
    ids: np.ndarray  # (K,) track ids, from 1
    classes: np.ndarray  # (K,) obj_id (0 when detections carry none)
    t: np.ndarray  # (K, 3) smoothed translation (mm; NaN when detections carry none)
    scores: np.ndarray  # (K,) score of the last matched detection

    def __len__(self):
        return len(self.ids)




def _predict_map():
    """x = F x, P = F P Fᵀ + Q (blocks) and t += ṫ as one affine map of a state row: row @ A + b."""
    A = np.eye(N_COLS)
    for q in range(4):
        A[VEL.start + q, POS.start + q] = 1.0  # value += rate
        A[PB.start + q, PA.start + q] = 2.0  # pa += 2 pb + pc
        A[PC.start + q, PA.start + q] = 1.0
        A[PC.start + q, PB.start + q] = 1.0  # pb += pc
    for k in range(3):
        A[TV.start + k, T.start + k] = 1.0  # t += ṫ
    b = np.zeros(N_COLS)
    b[PA], b[PC] = QA, QC
    return A, b


_A, _B = _predict_map()


KERNELS = ("auto", "c", "numpy")


class Sort:
    """``Sort(max_age=1, min_hits=3, iou_threshold=0.3).update(boxes, scores, classes, t) -> Tracks``.

    ``kernel``: "numpy" (pure numpy), "c" (the compiled frame of :mod:`hwangmod.track.kernel`; an error
    where it cannot be built) or "auto" (the default, or ``$HWANGMOD_SORT_KERNEL``: compiled where it
    builds, numpy otherwise). Every path gives the same tracks and ids."""

    def __init__(self, max_age: int = 1, min_hits: int = 3, iou_threshold: float = 0.3, t_alpha: float = 0.5,
                 t_beta: float = 0.1, kernel: str | None = None):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.t_alpha, self.t_beta = t_alpha, t_beta
        self.frame_count = 0
        self._next_id = 1
        # values u, v, s, r and rates u̇, v̇, ṡ, 0; per quantity the covariance block [[pa, pb], [pb, pc]]
        # (the rate of r is never excited: pb = pc = 0); translation t (mm) and its rate per frame; score
        self.st = np.zeros((0, N_COLS))
        self.iv = np.zeros((0, N_INT), np.int64)
        self._run = None
        self.kernel = kernel or os.environ.get("HWANGMOD_SORT_KERNEL") or "auto"
        if self.kernel not in KERNELS:
            raise HwangmodError(f"Sort: kernel {self.kernel!r} is none of {', '.join(KERNELS)}")
        if self.kernel != "numpy":
            from hwangmod.track import kernel as ck

            fn = ck.load()
            if fn is not None:
                self._run = ck.KernelRunner(fn, N_COLS, (iou_threshold, t_alpha, t_beta, _TINY, P0_POS, P0_VEL))
            elif self.kernel == "c":
                raise HwangmodError(f"Sort: kernel 'c' unavailable: {ck.status()}")

    def __len__(self):
        return len(self.st)

    @property
    def x(self) -> np.ndarray:
        """Kalman states [u, v, s, r, u̇, v̇, ṡ] (n, 7)."""
        return self.st[:, :7]

    @property
    def ids(self) -> np.ndarray:
        return self.iv[:, ID]

    @property
    def P(self) -> np.ndarray:
        """The full (n, 7, 7) covariances (for inspection and tests)."""
        st = self.st
        P = np.zeros((len(st), 7, 7))
        for q in range(4):
            P[:, q, q] = st[:, PA.start + q]
            if q < 3:
                P[:, q, 4 + q] = P[:, 4 + q, q] = st[:, PB.start + q]
                P[:, 4 + q, 4 + q] = st[:, PC.start + q]
        return P

    def _predict(self) -> np.ndarray:
        """Advance every track one frame (the numpy path); returns the predicted boxes (n, 4)."""
        st = self.st
        st[(st[:, 6] + st[:, 2]) <= 0, 6] = 0.0  # the original's guard against a negative area
        self.st = st = st @ _A + _B
        iv = self.iv
        iv[iv[:, SINCE] > 0, STREAK] = 0
        iv[:, SINCE] += 1
        return x_to_bbox(st)

    def update(self, boxes, scores=None, classes=None, t=None) -> Tracks:
        """One frame: ``boxes`` (N, 4) [x1, y1, x2, y2] px (an empty array or list for no detection),
        optional ``scores`` (N,), ``classes`` (N,) obj_id, ``t`` (N, 3) mm. Other shapes raise
        :class:`TrackInputError` naming the shape."""
        boxes = np.asarray(boxes, float)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            boxes = _empty_or_raise(boxes, "boxes", "(N, 4) [x1, y1, x2, y2]")
        n = len(boxes)
        for name, v, shape in (("scores", scores, (n,)), ("classes", classes, (n,)), ("t", t, (n, 3))):
            if v is not None and np.shape(v) != shape and not (n == 0 and np.size(v) == 0):
                raise TrackInputError(f"Sort.update: {name} has shape {np.shape(v)}, expected {shape} for {n} boxes")
        self.frame_count += 1
        if self._run is not None:
            return self._update_compiled(boxes, scores, classes, t)
        with np.errstate(invalid="ignore", divide="ignore"):
            pred = self._predict()
            ok = ~np.isnan(pred).any(axis=1)
            if not ok.all():
                self._keep(ok)
                pred = pred[ok]
            m, um_d = associate_fast(boxes, pred, self.iou_threshold)
            if len(m):
                self._update_matched(m[:, 1], m[:, 0], boxes, scores, classes, t)
            if len(um_d):
                self._add(boxes[um_d], None if scores is None else np.asarray(scores, float)[um_d],
                          None if classes is None else np.asarray(classes)[um_d],
                          None if t is None else np.asarray(t, float).reshape(-1, 3)[um_d])
            iv = self.iv
            out = (iv[:, SINCE] < 1) & ((iv[:, STREAK] >= self.min_hits) | (self.frame_count <= self.min_hits))
            order = np.flatnonzero(out)[::-1]  # newest first, as the original iterates reversed(trackers)
            so, io = self.st[order], iv[order]
            has_t = io[:, HAS_T] > 0
            tt = so[:, T] if has_t.all() else np.where(has_t[:, None], so[:, T], np.nan)
            res = Tracks(x_to_bbox(so), io[:, ID], io[:, CLS], tt, so[:, SCORE])
        alive = iv[:, SINCE] <= self.max_age
        if not alive.all():
            self._keep(alive)
        return res

    def _update_compiled(self, boxes, scores, classes, t) -> Tracks:
        rows = self._compiled_rows(boxes, scores, classes, t)
        return Tracks(rows[:, :4], rows[:, 4].astype(np.int64), rows[:, 6].astype(np.int64), rows[:, 7:10], rows[:, 5])

    def _compiled_rows(self, boxes, scores=None, classes=None, t=None) -> np.ndarray:
        """The compiled frame (frame_count already advanced) -> (K, 10) rows [x1 y1 x2 y2 id score class t]."""
        run = self._run
        run.par[:3] = self.iou_threshold, self.t_alpha, self.t_beta  # as the numpy path, read every frame
        rows, self._next_id = run.step(boxes, scores, classes, t, self.frame_count, self.min_hits, self.max_age,
                                       self._next_id, linear_sum_assignment)
        self.st, self.iv = run.st[:run.n], run.iv[:run.n]
        return rows

    def _update_matched(self, ti, di, boxes, scores, classes, t):
        """Kalman update of tracks ti with detections di: filterpy's Joseph form (I − K H) P (I − K H)ᵀ + K R Kᵀ
        written out for the four 2x2 blocks at once; then the book-keeping, class, score and translation."""
        st = self.st[ti]
        z = bbox_to_z(boxes[di])
        a, b, c = st[:, PA], st[:, PB], st[:, PC]
        S = a + RB
        k0, k1 = a / S, b / S
        y = z - st[:, POS]
        st[:, POS] += k0 * y
        st[:, VEL] += k1 * y
        m = 1.0 - k0
        bk = b - k1 * a
        kr = k0 * RB
        nc = (c - k1 * b) - k1 * bk + k1 * RB * k1
        st[:, PA], st[:, PB], st[:, PC] = m * a * m + kr * k0, m * bk + kr * k1, nc
        iv = self.iv
        iv[ti, HITS] += 1
        iv[ti, STREAK] += 1
        iv[ti, SINCE] = 0
        if classes is not None:
            iv[ti, CLS] = np.asarray(classes)[di]
        if scores is not None:
            st[:, SCORE] = np.asarray(scores, float)[di]
        if t is not None:
            new = np.asarray(t, float).reshape(-1, 3)[di]
            first = iv[ti, HAS_T] == 0
            r = new - st[:, T]
            st[:, T] = np.where(first[:, None], new, st[:, T] + self.t_alpha * r)
            st[:, TV] = np.where(first[:, None], 0.0, st[:, TV] + self.t_beta * r)
            iv[ti, HAS_T] = 1
        self.st[ti] = st

    def _add(self, boxes, scores, classes, t):
        k = len(boxes)
        st = np.zeros((k, N_COLS))
        st[:, POS] = bbox_to_z(boxes)
        st[:, PA] = P0_POS
        st[:, PC.start:PC.start + 3] = P0_VEL
        st[:, SCORE] = 1.0 if scores is None else scores
        iv = np.zeros((k, N_INT), np.int64)
        iv[:, ID] = np.arange(self._next_id, self._next_id + k)
        self._next_id += k
        if classes is not None:
            iv[:, CLS] = classes
        if t is not None:
            st[:, T] = t
            iv[:, HAS_T] = 1
        self.st = np.concatenate([self.st, st])
        self.iv = np.concatenate([self.iv, iv])

    def _keep(self, mask):
        self.st, self.iv = self.st[mask], self.iv[mask]


def associate_fast(dets: np.ndarray, trks: np.ndarray, iou_threshold: float):
    """Match detections (N,4) to predicted track boxes (M,4) as the original SORT's ``associate``:
    -> (matches (K,2) [det, trk], unmatched det indices, in the original's order)."""
    nd, nt = len(dets), len(trks)
    if nt == 0 or nd == 0:
        return _EMPTY_M, np.arange(nd)
    iou = iou_matrix(dets, trks)
    a = iou > iou_threshold
    s1, s0 = a.sum(1), a.sum(0)
    if s1.max() == 1 and s0.max() == 1:
        r, c = np.nonzero(a)
        dropped = _EMPTY_I
    else:
        r, c = linear_sum_assignment(-iou)
        keep = iou[r, c] >= iou_threshold
        dropped = r[~keep]
        r, c = r[keep], c[keep]
    assigned = np.zeros(nd, bool)
    assigned[r] = True
    assigned[dropped] = True
    # the original's order for new tracks: never-assigned detections, then those the IoU gate dropped
    m = np.empty((len(r), 2), int)
    m[:, 0], m[:, 1] = r, c
    return m, (np.flatnonzero(~assigned) if not len(dropped) else np.concatenate([np.flatnonzero(~assigned), dropped]))


class TrackInputError(HwangmodError, ValueError):
    """Detections of the wrong shape (a ValueError for library users, one line for the CLI)."""


def _empty_or_raise(a: np.ndarray, name: str, want: str) -> np.ndarray:
    """An empty array of any shape is "no detection"; any other shape than ``want`` is an error."""
    if a.size == 0:
        return _EMPTY_B
    raise TrackInputError(f"Sort.update: {name} has shape {a.shape}, expected {want}")


_EMPTY_B = np.empty((0, 4))
_EMPTY_M = np.empty((0, 2), int)
_EMPTY_I = np.empty(0, int)
