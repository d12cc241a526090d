"""Decode Cycles' multilayer EXR: linear RGB -> sRGB uint8, planar depth (m -> mm), object index.

Channel names (Blender 5): ``ViewLayer.Combined.{R,G,B,A}``, ``ViewLayer.Depth.Z`` (planar depth in
metres, background 1e10), ``ViewLayer.Object Index.X`` (the object's pass_index).
"""

from __future__ import annotations

import numpy as np

from hwangmod.core.errors import FormatError
from hwangmod.core.geometry import MM_PER_M

BACKGROUND_DEPTH_M = 1e9  # Cycles writes 1e10 where a ray escapes


def _channel(chans: dict, *suffixes):
    for suffix in suffixes:
        for name, ch in chans.items():
            if name.endswith(suffix):
                return np.asarray(ch.pixels)
    raise FormatError(f"EXR has no channel ending in {suffixes[0]} (have: {', '.join(sorted(chans))})")


def linear_to_srgb8(lin: np.ndarray) -> np.ndarray:
    lin = np.clip(np.nan_to_num(lin, nan=0.0), 0.0, 1.0)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * np.power(lin, 1 / 2.4) - 0.055)
    return np.clip(np.round(srgb * 255.0), 0, 255).astype(np.uint8)


def srgb8_to_linear(rgb: np.ndarray) -> np.ndarray:
    """uint8 sRGB -> linear float32 in 0..1, the inverse of :func:`linear_to_srgb8` on every 8-bit level."""
    s = np.asarray(rgb, np.float32) / np.float32(255.0)
    return np.where(s <= 0.04045, s / np.float32(12.92), ((s + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4)
                    ).astype(np.float32)


def read_passes(path) -> dict:
    """-> {"rgb": (H,W,3) uint8 sRGB, "rgb_linear": (H,W,3) float32 (the Combined pass, linear),
    "depth_mm": (H,W) float64 (0 = no surface), "index": (H,W) int32}."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            chans = {}
            for part in f.parts:
                chans.update(part.channels)
            if not chans:
                chans = f.channels()
    except Exception as exc:
        raise FormatError(f"cannot read EXR ({exc})", path) from None
    rgb = np.stack([_channel(chans, f"Combined.{c}") for c in "RGB"], axis=-1).astype(np.float64)
    z = _channel(chans, "Depth.Z", "Depth.V").astype(np.float64)
    idx = _channel(chans, "Object Index.X", "IndexOB.X").astype(np.float64)
    depth_mm = np.where(z < BACKGROUND_DEPTH_M, z * MM_PER_M, 0.0)
    return {"rgb": linear_to_srgb8(rgb), "rgb_linear": rgb.astype(np.float32), "depth_mm": depth_mm, "index": np.rint(idx).astype(np.int32)}
