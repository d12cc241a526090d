"""scene_gt_info computed exactly by the BOP toolkit's rules (calc_gt_info.py).

Inputs per instance: the amodal silhouette on a *canvas* that may extend past the image (canvas pixel
(0, 0) is image pixel (-pad_x, -pad_y); the toolkit uses 3W x 3H with pad = (W, H)), so parts truncated by
the image border count; the visible mask (image size) and the scene depth in mm (0 = invalid). Pixels of
the visible mask outside the canvas silhouette count as silhouette (the silhouette contains what is seen). Boxes are ``[x, y, w, h]`` with ``w = xmax - xmin`` (no +1);
``bbox_obj`` is not clipped; both boxes are ``[-1, -1, -1, -1]`` when nothing is visible.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import boxes

NO_BBOX = [-1, -1, -1, -1]


def mask_bbox(mask: np.ndarray, offset=(0, 0)) -> list[int]:
    """BOP ``[x, y, w, h]`` (w = xmax - xmin) of the set pixels of ``mask``, shifted by -offset; NO_BBOX when empty."""
    box = boxes.mask_bbox(mask, offset)
    return list(NO_BBOX) if box is None else boxes.to_bop_xywh(box)


def crop_to_image(mask_canvas: np.ndarray, pad, shape) -> np.ndarray:
    """The image-sized part of a canvas mask (zeros where the canvas does not cover the image)."""
    px, py = int(pad[0]), int(pad[1])
    h, w = shape
    out = np.zeros((h, w), bool)
    ch, cw = mask_canvas.shape
    x0, y0 = max(0, -px), max(0, -py)  # image coords covered by the canvas
    x1, y1 = min(w, cw - px), min(h, ch - py)
    if x1 > x0 and y1 > y0:
        out[y0:y1, x0:x1] = mask_canvas[y0 + py : y1 + py, x0 + px : x1 + px]
    return out


def _union_bbox(a: list[int], b: list[int]) -> list[int]:
    if a == NO_BBOX:
        return b
    if b == NO_BBOX:
        return a
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return [x0, y0, x1 - x0, y1 - y0]


def image_silhouette(mask_canvas: np.ndarray, pad, mask_visib: np.ndarray) -> np.ndarray:
    """The in-image amodal mask written as mask/*.png: canvas silhouette in the image, plus what is seen."""
    return crop_to_image(mask_canvas, pad, mask_visib.shape) | mask_visib


def calc_gt_info(mask_canvas: np.ndarray, pad, mask_visib: np.ndarray, depth_mm: np.ndarray) -> dict:
    """One scene_gt_info entry (plain ints / float)."""
    in_canvas = crop_to_image(mask_canvas, pad, mask_visib.shape)
    extra = mask_visib & ~in_canvas
    mask_in = in_canvas | extra
    px_all = int(np.count_nonzero(mask_canvas)) + int(np.count_nonzero(extra))
    px_valid = int(np.count_nonzero(depth_mm[mask_in] > 0))
    px_visib = int(np.count_nonzero(mask_visib))
    visib_fract = float(px_visib / px_all) if px_all > 0 else 0.0
    if px_visib > 0:
        bbox_obj = _union_bbox(mask_bbox(mask_canvas, offset=pad), mask_bbox(extra))
        bbox_visib = mask_bbox(mask_visib)
    else:
        bbox_obj, bbox_visib = list(NO_BBOX), list(NO_BBOX)
    return {
        "bbox_obj": bbox_obj,
        "bbox_visib": bbox_visib,
        "px_count_all": px_all,
        "px_count_valid": px_valid,
        "px_count_visib": px_visib,
        "visib_fract": visib_fract,
    }


def depth_to_distance(depth_mm: np.ndarray, K) -> np.ndarray:
    """Planar depth -> distance from the camera centre (the toolkit's depth_im_to_dist_im_fast)."""
    K = np.asarray(K, float)
    h, w = depth_mm.shape
    xs = (np.arange(w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(h) - K[1, 2]) / K[1, 1]
    return depth_mm * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)


def visib_mask_depth_test(depth_scene_mm, depth_gt_mm, K, delta_mm: float = 15.0) -> np.ndarray:
    """The toolkit's estimate_visib_mask_gt ('bop19'): visible where the object's distance is within
    ``delta`` of the scene's, or the scene depth is missing."""
    d_test = depth_to_distance(np.asarray(depth_scene_mm, float), K)
    d_gt = depth_to_distance(np.asarray(depth_gt_mm, float), K)
    return (d_gt > 0) & ((d_gt - d_test <= delta_mm) | (d_test == 0))
