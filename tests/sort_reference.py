"""SORT as the published code (abewley/sort, ``sort.py``) runs it: one filterpy Kalman object per track,
upstream's vectorised ``iou_batch``, its association loops and its per-frame book-keeping.

Kept as the executable specification and the speed baseline: tests (tests/test_sort_paths.py) require
:class:`hwangmod.track.sort.Sort` (and :mod:`hwangmod.track.sort_compat`) to give the same tracks and ids,
and bench/track.py (which puts tests/ on ``sys.path``) runs both on the same frames with the same repeats.
A test oracle, not product code: it lives under tests/ and ships in no wheel.

Faithful to the published code, operation for operation, so that its speed is upstream's speed:

- :class:`FilterpyKalmanFilter` performs filterpy 1.4.5's ``KalmanFilter`` arithmetic *and* its
  book-keeping (filterpy is not installed here): the constructor's arrays, ``predict`` (``x = F x``,
  ``P = alpha² F P Fᵀ + Q``, prior copies), ``update`` (measurement reshaped to a column, residual,
  ``S = H P Hᵀ + R``, ``inv(S)``, gain, Joseph-form covariance, a deep copy of z, posterior copies).
  ``ReferenceSort(kalman=filterpy.kalman.KalmanFilter)`` runs filterpy's own objects where it is installed.
- :class:`KalmanBoxTracker` builds F and H as upstream does (integer arrays), scales R, P and Q the same
  way, keeps the prediction history, and numbers trackers with a class-wide counter (``id + 1`` is the
  output id). :class:`ReferenceSort` resets that counter on construction, so that every run starts at 1
  (upstream continues it across ``Sort`` objects in one process; :mod:`hwangmod.track.sort_compat` mirrors
  upstream there).
- ``update`` predicts tracker by tracker, drops NaN predictions through ``np.ma.compress_rows(
  np.ma.masked_invalid(...))``, associates with upstream's loops (``d not in matched[:, 0]`` per detection
  and per tracker), updates, births and reaps tracks as upstream does.
- One deliberate difference, which favours the reference: upstream's ``linear_assignment`` tries
  ``import lap`` on every call and falls back to scipy when it is missing; here scipy's
  ``linear_sum_assignment`` is called directly (the same assignment without the failed import).

It shares no code with the production path: :func:`iou_batch` is not :func:`hwangmod.core.boxes.iou_matrix`,
and the filter is the full 7x7 one, so a bug in the shared box code or the block-diagonal filter cannot hide
in both. :class:`LeanKalmanFilter` is the same arithmetic without filterpy's copies (an earlier, faster
baseline, kept for comparison). Boxes are [x1, y1, x2, y2] px. Imports numpy and scipy only.
"""

from __future__ import annotations

import copy
import math
import sys

import numpy as np
from scipy.optimize import linear_sum_assignment


def _as_column(z, dim_z, ndim):
    """filterpy.common.reshape_z: a measurement as a (dim_z, 1) column."""
    z = np.atleast_2d(z)
    if z.shape[1] == dim_z:
        z = z.T
    if z.shape != (dim_z, 1):
        raise ValueError(f"z must be convertible to shape ({dim_z}, 1)")
    if ndim == 1:
        z = z[:, 0]
    if ndim == 0:
        z = z[0, 0]
    return z


class FilterpyKalmanFilter:
    """filterpy 1.4.5 ``KalmanFilter``: the attributes its constructor allocates, and ``predict`` /
    ``update`` with their checks, copies and saved intermediates (no control input, as SORT uses it)."""

    def __init__(self, dim_x, dim_z, dim_u=0):
        if dim_x < 1 or dim_z < 1 or dim_u < 0:
            raise ValueError("dim_x and dim_z must be >= 1, dim_u >= 0")
        self.dim_x, self.dim_z, self.dim_u = dim_x, dim_z, dim_u
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.B = None
        self.F = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self.R = np.eye(dim_z)
        self._alpha_sq = 1.0
        self.M = np.zeros((dim_x, dim_z))
        self.z = np.array([[None] * dim_z]).T
        self.K = np.zeros((dim_x, dim_z))
        self.y = np.zeros((dim_z, 1))
        self.S = np.zeros((dim_z, dim_z))
        self.SI = np.zeros((dim_z, dim_z))
        self._I = np.eye(dim_x)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self._log_likelihood = math.log(sys.float_info.min)
        self._likelihood = sys.float_info.min
        self._mahalanobis = None
        self.inv = np.linalg.inv

    def predict(self, u=None, B=None, F=None, Q=None):
        B = self.B if B is None else B
        F = self.F if F is None else F
        if Q is None:
            Q = self.Q
        elif np.isscalar(Q):
            Q = np.eye(self.dim_x) * Q
        if B is not None and u is not None:
            self.x = np.dot(F, self.x) + np.dot(B, u)
        else:
            self.x = np.dot(F, self.x)
        self.P = self._alpha_sq * np.dot(np.dot(F, self.P), F.T) + Q
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()

    def update(self, z, R=None, H=None):
        self._log_likelihood = self._likelihood = self._mahalanobis = None
        if z is None:
            self.z = np.array([[None] * self.dim_z]).T
            self.x_post, self.P_post = self.x.copy(), self.P.copy()
            self.y = np.zeros((self.dim_z, 1))
            return
        if R is None:
            R = self.R
        elif np.isscalar(R):
            R = np.eye(self.dim_z) * R
        if H is None:
            z = _as_column(z, self.dim_z, self.x.ndim)
            H = self.H
        self.y = z - np.dot(H, self.x)
        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        self.SI = self.inv(self.S)
        self.K = np.dot(PHT, self.SI)
        self.x = self.x + np.dot(self.K, self.y)
        I_KH = self._I - np.dot(self.K, H)
        self.P = np.dot(np.dot(I_KH, self.P), I_KH.T) + np.dot(np.dot(self.K, R), self.K.T)
        self.z = copy.deepcopy(z)
        self.x_post, self.P_post = self.x.copy(), self.P.copy()


class LeanKalmanFilter:
    """The same predict / Joseph-form update as :class:`FilterpyKalmanFilter`, without filterpy's checks,
    copies and saved intermediates (the earlier, faster baseline)."""

    def __init__(self, dim_x, dim_z):
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self.R = np.eye(dim_z)
        self._I = np.eye(dim_x)

    def predict(self):
        self.x = np.dot(self.F, self.x)
        self.P = np.dot(np.dot(self.F, self.P), self.F.T) + self.Q

    def update(self, z):
        y = z - np.dot(self.H, self.x)
        PHT = np.dot(self.P, self.H.T)
        S = np.dot(self.H, PHT) + self.R
        K = np.dot(PHT, np.linalg.inv(S))
        self.x = self.x + np.dot(K, y)
        I_KH = self._I - np.dot(K, self.H)
        self.P = np.dot(np.dot(I_KH, self.P), I_KH.T) + np.dot(np.dot(K, self.R), K.T)


KalmanFilter = FilterpyKalmanFilter  # the default: what upstream runs


def bbox_to_z(bbox):
    """[x1, y1, x2, y2] -> (4, 1) [u, v, s, r] (centre, area, aspect w/h)."""
    w, h = bbox[2] - bbox[0], bbox[3] - bbox[1]
    return np.array([bbox[0] + w / 2.0, bbox[1] + h / 2.0, w * h, w / float(h)]).reshape((4, 1))


def x_to_bbox(x, score=None):
    """State [u, v, s, r, ...] -> (1, 4) [x1, y1, x2, y2] (or (1, 5) with a score), as upstream."""
    w = np.sqrt(x[2] * x[3])
    h = x[2] / w
    if score is None:
        return np.array([x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0]).reshape((1, 4))
    return np.array([x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0, score]).reshape((1, 5))


class KalmanBoxTracker:
    """One track: a 7-state constant-velocity filter on [u, v, s, r, u̇, v̇, ṡ], set up as upstream."""

    count = 0

    def __init__(self, bbox, kalman=KalmanFilter):
        kf = kalman(dim_x=7, dim_z=4)
        kf.F = np.array([[1, 0, 0, 0, 1, 0, 0], [0, 1, 0, 0, 0, 1, 0], [0, 0, 1, 0, 0, 0, 1], [0, 0, 0, 1, 0, 0, 0],
                         [0, 0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 0, 1]])
        kf.H = np.array([[1, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0, 0]])
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0  # unobserved initial velocities: high uncertainty
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4] = bbox_to_z(bbox)
        self.kf = kf
        self.time_since_update = 0
        self.id = KalmanBoxTracker.count
        KalmanBoxTracker.count += 1
        self.history = []
        self.hits = 0
        self.hit_streak = 0
        self.age = 0

    def update(self, bbox):
        self.time_since_update = 0
        self.history = []
        self.hits += 1
        self.hit_streak += 1
        self.kf.update(bbox_to_z(bbox))

    def predict(self):
        if (self.kf.x[6] + self.kf.x[2]) <= 0:  # the predicted area would turn negative
            self.kf.x[6] *= 0.0
        self.kf.predict()
        self.age += 1
        if self.time_since_update > 0:
            self.hit_streak = 0
        self.time_since_update += 1
        self.history.append(x_to_bbox(self.kf.x))
        return self.history[-1]

    def get_state(self):
        return x_to_bbox(self.kf.x)


def iou_batch(bb_test, bb_gt):
    """IoU of every box in ``bb_test`` (N,4) with every box in ``bb_gt`` (M,4) -> (N, M), as upstream's
    ``iou_batch`` (broadcasting over the two sets; boxes [x1, y1, x2, y2], continuous coordinates, no +1)."""
    bb_gt = np.expand_dims(bb_gt, 0)
    bb_test = np.expand_dims(bb_test, 1)
    xx1 = np.maximum(bb_test[..., 0], bb_gt[..., 0])
    yy1 = np.maximum(bb_test[..., 1], bb_gt[..., 1])
    xx2 = np.minimum(bb_test[..., 2], bb_gt[..., 2])
    yy2 = np.minimum(bb_test[..., 3], bb_gt[..., 3])
    w = np.maximum(0.0, xx2 - xx1)
    h = np.maximum(0.0, yy2 - yy1)
    wh = w * h
    return wh / ((bb_test[..., 2] - bb_test[..., 0]) * (bb_test[..., 3] - bb_test[..., 1])
                 + (bb_gt[..., 2] - bb_gt[..., 0]) * (bb_gt[..., 3] - bb_gt[..., 1]) - wh)


def linear_assignment(cost):
    """Upstream's scipy branch: (K, 2) [row, col] pairs of the optimal assignment."""
    r, c = linear_sum_assignment(cost)
    return np.array(list(zip(r, c)))


def associate(detections, trackers, iou_threshold=0.3):
    """Upstream's ``associate_detections_to_trackers`` -> (matches (K,2) [det, trk], unmatched detections,
    unmatched trackers)."""
    if len(trackers) == 0:
        return np.empty((0, 2), dtype=int), np.arange(len(detections)), np.empty((0, 5), dtype=int)
    iou = iou_batch(detections, trackers)
    if min(iou.shape) > 0:
        a = (iou > iou_threshold).astype(np.int32)
        if a.sum(1).max() == 1 and a.sum(0).max() == 1:
            matched = np.stack(np.where(a), axis=1)
        else:
            matched = linear_assignment(-iou)
    else:
        matched = np.empty(shape=(0, 2))
    unmatched_dets = [d for d, _ in enumerate(detections) if d not in matched[:, 0]]
    unmatched_trks = [t for t, _ in enumerate(trackers) if t not in matched[:, 1]]
    matches = []
    for m in matched:
        if iou[m[0], m[1]] < iou_threshold:
            unmatched_dets.append(m[0])
            unmatched_trks.append(m[1])
        else:
            matches.append(m.reshape(1, 2))
    matches = np.concatenate(matches, axis=0) if matches else np.empty((0, 2), dtype=int)
    return matches, np.array(unmatched_dets), np.array(unmatched_trks)


class ReferenceSort:
    """Upstream's ``Sort``; ``kalman`` is the filter class (:class:`FilterpyKalmanFilter`,
    :class:`LeanKalmanFilter`, or filterpy's own ``KalmanFilter``).

    ``ids="created"`` numbers output ids as the published code has since 2016 (the tracker counter at birth
    plus one). ``ids="confirmed"`` is upstream's later ID management (``Sort(..., max_id_threshold)``): a
    per-tracker id handed out when a track is first reported, released when it is reaped, and with
    ``max_id_threshold`` the lowest free id once the counter passes the threshold."""

    def __init__(self, max_age=1, min_hits=3, iou_threshold=0.3, kalman=KalmanFilter, ids="created",
                 max_id_threshold=None):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.kalman = kalman
        self.trackers = []
        self.frame_count = 0
        KalmanBoxTracker.count = 0
        self.ids, self.max_id_threshold = ids, max_id_threshold
        self.active_ids = set()
        self.next_available_id = 1

    def get_next_id(self):
        """Upstream's managed ids (``ids="confirmed"``)."""
        thr = self.max_id_threshold
        if thr is None:
            while self.next_available_id in self.active_ids:
                self.next_available_id += 1
        else:
            while self.next_available_id in self.active_ids and self.next_available_id <= thr:
                self.next_available_id += 1
            if self.next_available_id > thr:
                free = [i for i in range(1, thr + 1) if i not in self.active_ids]
                self.next_available_id = free[0] if free else 1
        current = self.next_available_id
        self.active_ids.add(current)
        self.next_available_id += 1
        return current

    def _out_id(self, trk):
        if self.ids == "created":
            return trk.id + 1  # ids from 1 (MOT convention)
        if not hasattr(trk, "assigned_id"):
            trk.assigned_id = self.get_next_id()
        return trk.assigned_id

    def _forget(self, trk):
        if hasattr(trk, "assigned_id"):
            self.active_ids.discard(trk.assigned_id)

    def update(self, dets=np.empty((0, 5))):
        """dets (N, 5) [x1, y1, x2, y2, score] (or (N, 4)) -> (K, 5) [x1, y1, x2, y2, id]"""
        self.frame_count += 1
        trks = np.zeros((len(self.trackers), 5))
        to_del = []
        ret = []
        for t, trk in enumerate(trks):
            pos = self.trackers[t].predict()[0]
            trk[:] = [pos[0], pos[1], pos[2], pos[3], 0]
            if np.any(np.isnan(pos)):
                to_del.append(t)
        trks = np.ma.compress_rows(np.ma.masked_invalid(trks))
        for t in reversed(to_del):
            self.trackers.pop(t)
        matched, unmatched_dets, _ = associate(dets, trks, self.iou_threshold)
        for m in matched:
            self.trackers[m[1]].update(dets[m[0], :])
        for i in unmatched_dets:
            self.trackers.append(KalmanBoxTracker(dets[i, :], self.kalman))
        i = len(self.trackers)
        for trk in reversed(self.trackers):
            d = trk.get_state()[0]
            if trk.time_since_update < 1 and (trk.hit_streak >= self.min_hits or self.frame_count <= self.min_hits):
                ret.append(np.concatenate((d, [self._out_id(trk)])).reshape(1, -1))
            i -= 1
            if trk.time_since_update > self.max_age:
                self._forget(trk)
                self.trackers.pop(i)
        return np.concatenate(ret) if ret else np.empty((0, 5))
