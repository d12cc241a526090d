"""The network's input tensor for one image: RGB, and for ``rgbd`` models the depth image.

Channels (C, H, W) float32: RGB / 255 (the model normalises it with ImageNet's mean and std), then for
``rgbd`` the depth in metres (0 where the sensor gives none) and a validity channel (1 where depth > 0).
Training and inference build it here, so the two can never disagree. Depth is what the dataset item
carries (``BopDataset(depth="auto")``: the D435 model's ``depth_noisy`` when the data has it).
"""

from __future__ import annotations

import numpy as np

from hwangmod.core.errors import HwangmodError

MM_PER_INPUT_UNIT = 1000.0  # depth channel in metres


def network_input(image: np.ndarray, depth_mm: np.ndarray | None = None, mode: str = "rgb") -> np.ndarray:
    """(H, W, 3) uint8 RGB [+ (H, W) depth in mm] -> (3 or 5, H, W) float32 for ``mode`` rgb / rgbd."""
    rgb = np.ascontiguousarray(image.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)
    if mode == "rgb":
        return rgb
    if mode != "rgbd":
        raise HwangmodError(f"input must be 'rgb' or 'rgbd', got {mode!r}")
    if depth_mm is None:
        raise HwangmodError("an rgbd model needs a depth image (the dataset has no depth/ or depth_noisy/)")
    d = np.asarray(depth_mm, np.float32)
    if d.shape != image.shape[:2]:
        raise HwangmodError(f"depth {d.shape} and image {image.shape[:2]} differ in size")
    valid = (d > 0).astype(np.float32)
    return np.concatenate([rgb, (d / np.float32(MM_PER_INPUT_UNIT))[None], valid[None]], 0)
