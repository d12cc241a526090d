"""A RealSense-D435-like depth error model (numpy/OpenCV), applied to exact planar depth in mm.

* axial noise from Gaussian disparity noise of ``subpixel`` px: sigma_z = z^2 * subpixel / (f * B), Intel's
  stereo RMS formula (f in px of the depth image, baseline B in mm), then disparity quantised to 1/32 px;
* holes at depth discontinuities (3x3 max - min > edge_threshold_mm), which also removes thin leaf edges
  and petioles, plus random dropout of ``dropout`` of the pixels in small blobs;
* the working range: depth below ``min_mm`` or above ``max_mm`` is invalid (0).
"""

from __future__ import annotations

import cv2
import numpy as np

DISPARITY_STEP = 1.0 / 32.0


def rms_error_mm(z_mm, f_px: float, baseline_mm: float, subpixel: float) -> np.ndarray:
    """Intel's RMS depth error: z^2 * subpixel / (f * B)."""
    return np.asarray(z_mm, float) ** 2 * subpixel / (f_px * baseline_mm)


def realsense_d435(depth_mm: np.ndarray, f_px: float, rng: np.random.Generator, subpixel=0.08, baseline_mm=50.0,
                   edge_threshold_mm=40.0, dropout=0.01, min_mm=105.0, max_mm=10000.0) -> np.ndarray:
    z = np.asarray(depth_mm, np.float64)
    valid = z > 0
    fb = f_px * baseline_mm
    disp = np.where(valid, fb / np.where(valid, z, 1.0), 0.0)
    disp = disp + rng.normal(0.0, subpixel, z.shape)
    disp = np.round(disp / DISPARITY_STEP) * DISPARITY_STEP
    out = np.where(valid & (disp > 0), fb / np.where(disp > 0, disp, 1.0), 0.0)
    k = np.ones((3, 3), np.uint8)
    zf = z.astype(np.float32)
    big = np.where(valid, zf, np.float32(1e6)).astype(np.float32)
    rng_max = cv2.dilate(zf, k)
    rng_min = cv2.erode(big, k)
    out[(rng_max - rng_min) > edge_threshold_mm] = 0.0
    if dropout > 0:
        seeds = (rng.random(z.shape) < dropout / 5.0).astype(np.uint8)
        out[cv2.dilate(seeds, np.ones((2, 2), np.uint8)) > 0] = 0.0
    out[(out < min_mm) | (out > max_mm)] = 0.0
    return out
