"""Translation from the depth image: the visible surface's depth plus the model's radius along the ray.

A network's t has a good direction (the projected centre is found to about a pixel) but a poor length
from RGB alone (depth from apparent size). With a depth image the length follows from geometry: the ray
d0 through the predicted centre pixel, the model's radius r along that ray (from the model points under
the predicted rotation: the surface seen from the camera), and the visible pixels near the centre. For
each pixel p_i (back-projected, planar depth, mm) on a sphere of radius r about c = s · d0, solving
|p_i − s d0| = r on the far side gives s_i = p_i·d0 + sqrt(r² − ℓ_i²) (ℓ_i: p_i's distance from the ray);
s is the median of the s_i, so leaves in front of part of the fruit do not move it. t = s · d0.

The fit keeps the network's t when too few valid pixels fall in the window (holes, a leaf over the
centre) or s moves further than ``max_change`` of |t|. Units: mm; OpenCV camera frame; K of the depth
image (the caller passes both at the same size).
"""

from __future__ import annotations

import numpy as np

WINDOW = 0.6  # window radius, as a fraction of the fruit's apparent radius (px)
MIN_PIXELS = 6
MAX_CHANGE = 0.25  # largest accepted |s - |t0|| / |t0|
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


def fit_translation(depth_mm: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, pts: np.ndarray,
                    window: float = WINDOW, min_pixels: int = MIN_PIXELS, max_change: float = MAX_CHANGE):
    """-> (t' (3,) mm, used: bool). ``depth_mm`` (H, W) with 0 = invalid, ``K`` its intrinsics, ``R``/``t``
    the network's pose (model -> camera), ``pts`` (P, 3) model surface points in mm."""
    t = np.asarray(t, float)
    K = np.asarray(K, float)
    Kinv = np.linalg.inv(K)
    s0 = float(np.linalg.norm(t))
    if t[2] <= 0 or s0 == 0:
        return t, False
    d0 = t / s0
    r = radius_along(pts, np.asarray(R, float).T @ -d0)
    u0, v0 = (K @ t)[:2] / t[2]
    rho = max(1.5, window * K[0, 0] * r / t[2])  # window radius in px
    H, W = depth_mm.shape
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
    p = rays * D[keep][:, None]
    along = p @ d0
    lat2 = np.maximum((p * p).sum(1) - along**2, 0.0)
    ok = lat2 < r * r
    if ok.sum() < min_pixels:
        return t, False
    s = float(np.median(along[ok] + np.sqrt(r * r - lat2[ok])))
    if abs(s - s0) > max_change * s0:
        return t, False
    return s * d0, True
