"""SORT as the published code (abewley/sort) writes it: one filterpy Kalman object per track, and upstream's
vectorised ``iou_batch``.

Kept as the executable specification: tests require :class:`hwangmod.track.sort.Sort` to give the same
tracks on random sequences, and bench/track.py runs both on the same frames with the same repeats. Not for
production use.

It deliberately shares no code with the production path: its IoU (:func:`iou_batch`, upstream's
broadcasting form, no input normalisation) is not :func:`hwangmod.boxes.iou_matrix`, and its Kalman filter
is filterpy's full 7x7 form, so a bug in the shared box code or the block-diagonal filter cannot hide in
both. It is as fast as the published code: the same numpy calls per track and per frame (its
:class:`KalmanFilter` is filterpy's arithmetic without filterpy's bookkeeping copies; ``ReferenceSort(kalman=
filterpy.kalman.KalmanFilter)`` runs upstream's exact filter objects where filterpy is installed).
Boxes are [x1, y1, x2, y2] px. Imports numpy and scipy only.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


class KalmanFilter:
    """The subset of filterpy.kalman.KalmanFilter SORT uses (predict; Joseph-form update)."""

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


def _z(b):
    w, h = b[2] - b[0], b[3] - b[1]
    return np.array([b[0] + w / 2.0, b[1] + h / 2.0, w * h, w / float(h)]).reshape((4, 1))


def _box(x):
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.sqrt(x[2] * x[3])
        h = x[2] / w
    return np.array([x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0]).reshape((1, 4))


class KalmanBoxTracker:
    count = 0

    def __init__(self, bbox, kalman=KalmanFilter):
        kf = kalman(7, 4)
        kf.F = np.array([[1, 0, 0, 0, 1, 0, 0], [0, 1, 0, 0, 0, 1, 0], [0, 0, 1, 0, 0, 0, 1], [0, 0, 0, 1, 0, 0, 0],
                         [0, 0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 0, 1]], float)
        kf.H = np.array([[1, 0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0, 0]], float)
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4] = _z(bbox)
        self.kf = kf
        self.time_since_update = 0
        self.id = KalmanBoxTracker.count
        KalmanBoxTracker.count += 1
        self.hits = 0
        self.hit_streak = 0
        self.age = 0

    def update(self, bbox):
        self.time_since_update = 0
        self.hits += 1
        self.hit_streak += 1
        self.kf.update(_z(bbox))

    def predict(self):
        if self.kf.x[6] + self.kf.x[2] <= 0:
            self.kf.x[6] *= 0.0
        self.kf.predict()
        self.age += 1
        if self.time_since_update > 0:
            self.hit_streak = 0
        self.time_since_update += 1
        return _box(self.kf.x)

    def get_state(self):
        return _box(self.kf.x)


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


def associate(dets, trks, thr):
    if len(trks) == 0:
        return np.empty((0, 2), int), np.arange(len(dets)), np.empty((0,), int)
    iou = iou_batch(dets, trks)
    if min(iou.shape) > 0:
        a = (iou > thr).astype(np.int32)
        if a.sum(1).max() == 1 and a.sum(0).max() == 1:
            mi = np.stack(np.where(a), axis=1)
        else:
            mi = np.stack(linear_sum_assignment(-iou), axis=1)
    else:
        mi = np.empty((0, 2), int)
    ud = [d for d in range(len(dets)) if d not in mi[:, 0]]
    ut = [t for t in range(len(trks)) if t not in mi[:, 1]]
    matches = []
    for m in mi:
        if iou[m[0], m[1]] < thr:
            ud.append(m[0])
            ut.append(m[1])
        else:
            matches.append(m.reshape(1, 2))
    matches = np.concatenate(matches, axis=0) if matches else np.empty((0, 2), int)
    return matches, np.array(ud), np.array(ut)


class ReferenceSort:
    """Upstream's ``Sort``; ``kalman`` is the filter class (this module's :class:`KalmanFilter`, or
    filterpy's ``KalmanFilter``, which has the same constructor and attributes)."""

    def __init__(self, max_age=1, min_hits=3, iou_threshold=0.3, kalman=KalmanFilter):
        self.max_age, self.min_hits, self.iou_threshold = max_age, min_hits, iou_threshold
        self.kalman = kalman
        self.trackers = []
        self.frame_count = 0
        KalmanBoxTracker.count = 0

    def update(self, dets=np.empty((0, 4))):
        """dets (N, 4) [x1, y1, x2, y2] -> (K, 5) [x1, y1, x2, y2, id]"""
        self.frame_count += 1
        trks = np.zeros((len(self.trackers), 4))
        to_del = []
        for t in range(len(trks)):
            pos = self.trackers[t].predict()[0]
            trks[t] = pos
            if np.any(np.isnan(pos)):
                to_del.append(t)
        trks = trks[np.all(np.isfinite(trks), axis=1)]
        for t in reversed(to_del):
            self.trackers.pop(t)
        matched, um_d, _ = associate(dets, trks, self.iou_threshold)
        for m in matched:
            self.trackers[m[1]].update(dets[m[0]])
        for i in um_d:
            self.trackers.append(KalmanBoxTracker(dets[i], self.kalman))
        ret = []
        i = len(self.trackers)
        for trk in reversed(self.trackers):
            d = trk.get_state()[0]
            if trk.time_since_update < 1 and (trk.hit_streak >= self.min_hits or self.frame_count <= self.min_hits):
                ret.append(np.concatenate((d, [trk.id + 1])).reshape(1, -1))
            i -= 1
            if trk.time_since_update > self.max_age:
                self.trackers.pop(i)
        return np.concatenate(ret) if ret else np.empty((0, 5))
