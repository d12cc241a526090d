"""Augmentation that keeps poses exact (6D) and ripeness colour meaningful.

6D (EfficientPose): rotate the image by θ about the principal point and scale it by s. The pose follows:
R' = Rz(−θ) R and t' = (Rz(−θ) t)_xy, t'_z = t_z / s (Rz about the camera's optical axis; image rotation
by +θ in OpenCV's convention turns camera-frame points by −θ because y points down). The projected object
centre moves exactly with the image; other points to first order. A depth image turns with the image
(nearest neighbour, 0 outside) and its values scale by 1 / s: exact for s = 1, which is why RGB-D training
rotates only (zooming a real scene would scale the fruit's radius too). Colour: brightness, contrast and
saturation within ±20 %, Gaussian noise — no hue shift, inversion or solarisation, which would turn
ripe into unripe.
"""

from __future__ import annotations

import cv2
import numpy as np


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def augment_6d(image: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, angle_deg: float, scale: float,
               masks: np.ndarray | None = None, depth: np.ndarray | None = None):
    """-> (image', R' (N,3,3), t' (N,3), masks') for a rotation by ``angle_deg`` and a zoom by ``scale``;
    with ``depth`` (H, W) mm, -> (image', R', t', masks', depth')."""
    H, W = image.shape[:2]
    M = cv2.getRotationMatrix2D((float(K[0, 2]), float(K[1, 2])), angle_deg, scale)
    out = cv2.warpAffine(image, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    Rz = rot_z(-np.radians(angle_deg))
    R2 = np.einsum("ij,njk->nik", Rz, np.asarray(R, float).reshape(-1, 3, 3))
    t2 = np.asarray(t, float).reshape(-1, 3) @ Rz.T
    t2[:, 2] = np.asarray(t, float).reshape(-1, 3)[:, 2] / scale
    m2 = None
    if masks is not None:
        m2 = np.array([cv2.warpAffine(m.astype(np.uint8), M, (W, H), flags=cv2.INTER_NEAREST) > 0 for m in masks],
                      bool).reshape(-1, H, W)
    if depth is None:
        return out, R2, t2, m2
    d2 = cv2.warpAffine(np.asarray(depth, np.float32), M, (W, H), flags=cv2.INTER_NEAREST,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=0.0) / np.float32(scale)
    return out, R2, t2, m2, d2


def augment_colour(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    im = image.astype(np.float32)
    im = im * rng.uniform(0.8, 1.2)  # brightness
    mean = im.mean()
    im = (im - mean) * rng.uniform(0.8, 1.2) + mean  # contrast
    grey = im.mean(axis=2, keepdims=True)
    im = grey + (im - grey) * rng.uniform(0.8, 1.2)  # saturation (hue unchanged)
    im = im + rng.normal(0, rng.uniform(0, 4), im.shape)
    return np.clip(im, 0, 255).astype(np.uint8)
