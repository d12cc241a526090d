"""Image quality of a render against a reference: PSNR and SSIM over all pixels or a mask (no bpy).

Images are 8-bit sRGB (H, W, 3) uint8, exactly as ``rgb/`` stores them before JPEG; the data range is
255. PSNR over a mask is 10·log10(255² / MSE) with the MSE over the masked pixels' channels. SSIM is Wang
et al. (2004) as scikit-image computes it (11×11 Gaussian window, σ = 1.5, K1 = 0.01, K2 = 0.03,
population covariances): the SSIM map averaged over all pixels, or over the masked ones (the window
still sees the pixels around the mask, as a viewer does). ``fruit_mask`` selects the fruit pixels of an
index pass (:mod:`hwangmod.scene.index_pass` ids). ``cheapest`` picks the default of a cost–quality table.
"""

from __future__ import annotations

import numpy as np

from hwangmod.scene.index_pass import DOME_ID, FRUIT_ID0

DATA_RANGE = 255.0


def fruit_mask(index: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose index-pass id is a fruit's (FRUIT_ID0 .. DOME_ID - 1)."""
    index = np.asarray(index)
    return (index >= FRUIT_ID0) & (index < DOME_ID)


def _check(test, ref, mask):
    test, ref = np.asarray(test), np.asarray(ref)
    if test.shape != ref.shape or test.ndim != 3 or test.shape[2] != 3:
        raise ValueError(f"images must both be (H, W, 3), got {test.shape} and {ref.shape}")
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != test.shape[:2]:
            raise ValueError(f"mask must be {test.shape[:2]}, got {mask.shape}")
        if not mask.any():
            raise ValueError("mask selects no pixel")
    return test.astype(np.float64), ref.astype(np.float64), mask


def psnr(test, ref, mask=None) -> float:
    """PSNR in dB of ``test`` against ``ref`` (8-bit images), over ``mask`` (H, W) if given; inf if equal."""
    t, r, mask = _check(test, ref, mask)
    d = (t - r) ** 2
    mse = float(d[mask].mean() if mask is not None else d.mean())
    return float("inf") if mse == 0.0 else float(10.0 * np.log10(DATA_RANGE ** 2 / mse))


def ssim(test, ref, mask=None) -> float:
    """Mean SSIM (scikit-image's Gaussian-window form, colour channels averaged) over ``mask`` or all pixels."""
    from hwangmod.core.errors import require

    structural_similarity = require("skimage.metrics", "dev").structural_similarity
    t, r, mask = _check(test, ref, mask)
    _, full = structural_similarity(t, r, data_range=DATA_RANGE, channel_axis=2, gaussian_weights=True, sigma=1.5,
                                    use_sample_covariance=False, full=True)
    m = full.mean(axis=2)
    return float(m[mask].mean() if mask is not None else m.mean())


TIME_TOLERANCE = 0.05  # costs this close to the cheapest are within a timing's run-to-run noise here


def cheapest(rows: list[dict], min_psnr: float, cost="s_per_image", quality="psnr_fruit_min",
             tolerance=TIME_TOLERANCE) -> dict | None:
    """The row of least ``cost`` whose ``quality`` is at least ``min_psnr`` (None when no row reaches it);
    rows costing at most (1 + ``tolerance``) x that count as equally cheap, and the best quality of them wins."""
    ok = [r for r in rows if r[quality] >= min_psnr]
    if not ok:
        return None
    least = min(r[cost] for r in ok)
    return max((r for r in ok if r[cost] <= least * (1 + tolerance)), key=lambda r: (r[quality], -r[cost]))
