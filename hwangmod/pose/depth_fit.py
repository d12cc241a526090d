"""Translation from the depth image: the visible surface's depth plus the model's radius along the ray.

A network's t has a good direction (the projected centre is found to about a pixel) but a poor length
from RGB alone (depth from apparent size). With a depth image the length follows from geometry: the ray
d0 through the predicted centre pixel, the model's radius r along that ray (from the model points under
the predicted rotation: the surface seen from the camera), and the visible pixels near the centre. For
each pixel p_i (back-projected, planar depth, mm) on a sphere of radius r about c = s · d0, solving
|p_i − s d0| = r on the far side gives s_i = p_i·d0 + sqrt(r² − ℓ_i²) (ℓ_i: p_i's distance from the ray).
Pixels of the fruit agree on s; a leaf in front or the background behind give other values. So s is the
median of the densest ``CLUSTER_MM``-wide run of s_i within ``GATE`` of the network's |t| (a leaf over
part of the window does not move it). The window is ``WINDOW`` of the fruit's apparent disc.
t = s · d0. Then (``lateral``) the agreeing pixels fix the centre in 3D as well: Gauss-Newton for the
centre c of the sphere of radius r through them, from s · d0 (5 steps, then again without the pixels
more than ``TRIM_MM`` off the sphere, up to 3 rounds; kept unless it moves more than r / 2),
which corrects the network's direction too (a pixel of direction error is ~2.6 mm at 40 cm here).

The fit keeps the network's t when no run of at least ``MIN_PIXELS`` pixels agrees (holes, the fruit
hidden). Units: mm; OpenCV camera frame; K of the depth image (the caller passes both at the same size).
"""

from __future__ import annotations

import numpy as np

WINDOW = 0.95  # window radius, as a fraction of the fruit's apparent radius (px)
MIN_PIXELS = 6
GATE = (30.0, 0.15)  # s_i within max(30 mm, 15 % of |t0|) of the network's |t0| are candidates
CLUSTER_MM = 10.0  # width of the run of agreeing s_i
TRIM_MM = 3.0  # the 3D fit drops pixels further than this (or 3 MAD) from its sphere, then refits
MAX_MOVE = 0.5  # the 3D fit is kept only when it moves the centre less than this fraction of r
ANGLE_DEG = 20.0  # model points within this angle of the ray give its radius


def radius_along(pts: np.ndarray, direction: np.ndarray, angle_deg: float = ANGLE_DEG) -> float:
    """Mean distance from the model origin of the surface points within ``angle_deg`` of ``direction``
    (model frame); the 8 nearest in angle when fewer lie inside."""
    pts = np.asarray(pts, float)
    n = np.linalg.norm(pts, axis=1)
    cos = pts @ (direction / np.linalg.norm(direction)) / np.maximum(n, 1e-9)
    near = cos >= np.cos(np.radians(angle_deg))
    if near.sum() < 3:
        near = np.argsort(-cos)[:8]
    return float(n[near].mean())


def _length(p: np.ndarray, d0: np.ndarray, r: float, s0: float, min_pixels: int):
    """The ray length s from back-projected pixels ``p`` (N, 3) on the sphere of radius ``r`` and the
    pixels that agree on it (inliers, (M, 3)), or None."""
    along = p @ d0
    lat2 = np.maximum((p * p).sum(1) - along**2, 0.0)
    ok = lat2 < r * r
    si = along[ok] + np.sqrt(r * r - lat2[ok])
    gate = np.abs(si - s0) <= max(GATE[0], GATE[1] * s0)
    si, p = si[gate], p[ok][gate]
    if len(si) < min_pixels:
        return None
    order = np.argsort(si)
    si, p = si[order], p[order]
    end = np.searchsorted(si, si + CLUSTER_MM, side="right")
    k = int(np.argmax(end - np.arange(len(si))))
    if end[k] - k < min_pixels:
        return None
    return float(np.median(si[k:end[k]])), p[k:end[k]]


def _centre(p: np.ndarray, c: np.ndarray, r: float, iters: int = 5, rounds: int = 3) -> np.ndarray:
    """Gauss-Newton for the centre c of a sphere of radius r through the points p (N, 3); after each
    round the points further than max(TRIM_MM, 3 MAD) from the sphere (a neighbouring fruit, a leaf
    edge) are dropped and the fit repeated."""
    for _ in range(rounds):
        for _ in range(iters):
            v = p - c
            n = np.linalg.norm(v, axis=1)
            J = -v / n[:, None]
            A = J.T @ J
            if np.linalg.cond(A) > 1e6:
                return c
            c = c - np.linalg.solve(A, J.T @ (n - r))
        e = np.abs(np.linalg.norm(p - c, axis=1) - r)
        keep = e <= max(TRIM_MM, 3.0 * np.median(e))
        if keep.all() or keep.sum() < MIN_PIXELS:
            break
        p = p[keep]
    return c


def fit_translation(depth_mm: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, pts: np.ndarray,
                    window: float = WINDOW, min_pixels: int = MIN_PIXELS, lateral: bool = True):
    """-> (t' (3,) mm, used: bool). ``depth_mm`` (H, W) with 0 = invalid, ``K`` its intrinsics, ``R``/``t``
    the network's pose (model -> camera), ``pts`` (P, 3) model surface points in mm."""
    t = np.asarray(t, float)
    K = np.asarray(K, float)
    s0 = float(np.linalg.norm(t))
    if t[2] <= 0 or s0 == 0:
        return t, False
    d0 = t / s0
    r = radius_along(pts, np.asarray(R, float).T @ -d0)
    u0, v0 = (K @ t)[:2] / t[2]
    H, W = depth_mm.shape
    Kinv = np.linalg.inv(K)
    rho = max(1.5, window * K[0, 0] * r / t[2])  # window radius in px
    x0, x1 = int(max(0, np.floor(u0 - rho))), int(min(W - 1, np.ceil(u0 + rho)))
    y0, y1 = int(max(0, np.floor(v0 - rho))), int(min(H - 1, np.ceil(v0 + rho)))
    if x1 < x0 or y1 < y0:
        return t, False
    ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    D = depth_mm[y0:y1 + 1, x0:x1 + 1].astype(float)
    keep = (D > 0) & ((xs - u0) ** 2 + (ys - v0) ** 2 <= rho * rho)
    if keep.sum() < min_pixels:
        return t, False
    rays = np.stack([xs[keep], ys[keep], np.ones(keep.sum())], 1) @ Kinv.T  # z = 1
    fit = _length(rays * D[keep][:, None], d0, r, s0, min_pixels)
    if fit is None:
        return t, False
    c = fit[0] * d0
    if lateral:
        c2 = _centre(fit[1], c, r)
        c = c2 if np.linalg.norm(c2 - c) < MAX_MOVE * r else c
    return c, True
