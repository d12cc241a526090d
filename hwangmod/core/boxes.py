"""2D boxes: the projected box of a posed model, the box of a mask, IoU. The one home of box conventions.

Convention (every box in hwangmod's code, unless a file format says otherwise):
* ``[x1, y1, x2, y2]`` float, in pixels, OpenCV pixel centres (pixel i is centred at u = i);
* a projected box spans the projected points' centres (no +1 on the max corner);
* points with z <= :data:`NEAR` (mm, camera frame) are dropped; a box of no point is ``None``.

Training code gets pixel-edge boxes from :class:`hwangmod.data.BopDataset` (``[x1, y1, x2 + 1, y2 + 1]``
of the BOP box, so they scale exactly when the image is resized); that is the one other convention.
File formats convert at their edge: BOP's ``bbox_obj``/``bbox_visib`` are ``[x, y, x2 - x1, y2 - y1]``
(:func:`to_bop_xywh`), COCO's ``bbox`` adds one pixel (:func:`to_coco_xywh`). Imports numpy and
hwangmod.core.geometry only, so every layer may use it.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core.geometry import project, project_cam

_TINY = np.finfo(float).tiny
NEAR = 1e-6  # camera-frame z (any length unit) at or below which a point is behind the camera


def box_of_points(uv, z) -> np.ndarray | None:
    """[x1, y1, x2, y2] of projected points ``uv`` (N,2) whose depth ``z`` is in front; None if none is."""
    front = np.asarray(z) > NEAR
    if not front.any():
        return None
    uv = np.asarray(uv, float)[front]
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def projected_box(K, R, t, pts) -> np.ndarray | None:
    """Box of model points ``pts`` (N,3) posed by (R, t) and projected with K (see the module rules)."""
    return box_of_points(*project(K, R, t, pts))


def projected_box_cam(K, pts_cam) -> np.ndarray | None:
    """Box of camera-frame points (N,3)."""
    return box_of_points(*project_cam(K, pts_cam))


def mask_bbox(mask, offset=(0, 0)) -> tuple[int, int, int, int] | None:
    """Inclusive pixel box (x1, y1, x2, y2) of the set pixels of ``mask``, shifted by ``-offset``
    (canvas -> image coordinates); None when the mask is empty."""
    m = np.asarray(mask)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(m[rows[0] : rows[-1] + 1].any(axis=0))  # columns over the row span only
    ox, oy = int(offset[0]), int(offset[1])
    return int(cols[0]) - ox, int(rows[0]) - oy, int(cols[-1]) - ox, int(rows[-1]) - oy


def to_bop_xywh(box) -> list[int]:
    """Inclusive pixel box -> BOP ``[x, y, w, h]`` with ``w = x2 - x1`` (the toolkit's calc_2d_bbox)."""
    x1, y1, x2, y2 = (int(v) for v in box)
    return [x1, y1, x2 - x1, y2 - y1]


def to_coco_xywh(box) -> list[int]:
    """Inclusive pixel box -> COCO ``[x, y, w, h]`` with ``w = x2 - x1 + 1`` (pycocotools' toBbox)."""
    x1, y1, x2, y2 = (int(v) for v in box)
    return [x1, y1, x2 - x1 + 1, y2 - y1 + 1]


def iou_matrix(a, b) -> np.ndarray:
    """IoU of every box in ``a`` (N,4) with every box in ``b`` (M,4); 0 where the union is empty, NaN for a
    NaN box. On SORT's hot path (10-50 boxes per frame): no copies of float arrays, no errstate."""
    a = np.asarray(a, float).reshape(-1, 4)
    b = np.asarray(b, float).reshape(-1, 4)
    xx1 = np.maximum(a[:, None, 0], b[None, :, 0])
    yy1 = np.maximum(a[:, None, 1], b[None, :, 1])
    xx2 = np.minimum(a[:, None, 2], b[None, :, 2])
    yy2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.maximum(0.0, xx2 - xx1) * np.maximum(0.0, yy2 - yy1)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return inter / np.maximum(union, _TINY)  # an empty union has inter = 0: 0 / tiny = 0


def iou(a, b) -> float:
    """IoU of two boxes [x1, y1, x2, y2]."""
    return float(iou_matrix(a, b)[0, 0])
