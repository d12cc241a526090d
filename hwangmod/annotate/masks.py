"""Masks from poses: per-instance BOP annotations of one image, the one annotator of every path.

Input: the image's intrinsics ``K`` and size, each instance's model-to-camera pose (``R`` 3x3, ``t`` mm,
OpenCV camera frame), the models (vertices in mm, faces), the instance pass (``index``: instance ``g`` is
seen where ``index == index_pass.fruit_index(g)``; other ids are occluders or background) and the scene
depth (planar Z, mm, 0 = invalid). The renderer (farm/runner.py, from its index pass), real-image labelling (annotate/label.py,
from a rasterisation of the labelled fruit) both use :func:`annotate_image`; mix copies finished annotations.

* visible mask: from the instance pass (exact: a leaf touching a fruit does not count as fruit), or,
  with ``visibility="depth_test"``, the toolkit's depth test (``delta_mm``) against the scene depth;
* amodal mask: the fruit rasterised at its pose within a canvas padded by one image size on every side (the
  toolkit's 3W x 3H; only the object's projected box is rasterised), same pixel centres as the render. A
  pixel the renderer saw as the fruit is part of its silhouette, so mask_visib is a subset of mask;
* gt_info: :func:`hwangmod.bop.gt_info.calc_gt_info` (the toolkit's rules).

Imports numpy, hwangmod.core.geometry, hwangmod.core.raster and hwangmod.bop (never scene/ or farm/).
"""

from __future__ import annotations

import numpy as np

from hwangmod.bop import gt_info as gti
from hwangmod.bop.writer import Instance
from hwangmod.core.boxes import projected_box_cam
from hwangmod.core.geometry import transform
from hwangmod.core.raster import rasterize, silhouette
from hwangmod.scene.index_pass import fruit_index

VISIBILITY_MODES = ("instance", "depth_test")
DEFAULT_DELTA_MM = 15.0  # the toolkit's depth-test tolerance


def amodal_canvas(K, width: int, height: int, verts_cam, faces):
    """Silhouette within the toolkit's 3W x 3H canvas, rasterised only over the object's projected box.

    ``verts_cam``: camera-frame vertices (mm). Returns (mask_canvas, pad): canvas pixel (0, 0) is image
    pixel (-pad_x, -pad_y). The box is the projected vertices' (z > NEAR) widened by one pixel, clipped to
    the canvas; a mesh entirely behind the camera gives an empty 1 x 1 canvas.
    """
    K = np.asarray(K, float)
    box = projected_box_cam(K, verts_cam)
    if box is None:
        return np.zeros((1, 1), bool), (0, 0)
    x0 = int(np.clip(np.floor(box[0]) - 1, -width, 2 * width - 1))
    x1 = int(np.clip(np.ceil(box[2]) + 1, -width, 2 * width - 1))
    y0 = int(np.clip(np.floor(box[1]) - 1, -height, 2 * height - 1))
    y1 = int(np.clip(np.ceil(box[3]) + 1, -height, 2 * height - 1))
    Kc = K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    return silhouette(Kc, x1 - x0 + 1, y1 - y0 + 1, verts_cam, faces), (-x0, -y0)


def annotate_image(K, width: int, height: int, poses, models, index, depth_mm, visibility: str = "instance",
                   delta_mm: float = DEFAULT_DELTA_MM) -> list[Instance]:
    """One :class:`~hwangmod.bop.writer.Instance` per pose, in gt_id order.

    ``poses``: [(obj_id, R_m2c (3,3), t_m2c (3,) mm)]; ``models``: {obj_id: mesh with ``vertices`` (N,3)
    mm and ``faces`` (M,3)}; ``index`` (H,W) int: instance g is seen where it equals
    ``index_pass.fruit_index(g)`` (used in ``"instance"`` mode); ``depth_mm`` (H,W): scene depth, 0 = invalid.
    """
    if visibility not in VISIBILITY_MODES:
        raise ValueError(f"visibility must be one of {VISIBILITY_MODES}, got {visibility!r}")
    K = np.asarray(K, float)
    out = []
    for g, (obj_id, R, t) in enumerate(poses):
        m = models[obj_id]
        vc = transform(R, t, m.vertices)
        canvas, pad = amodal_canvas(K, width, height, vc, m.faces)
        if visibility == "depth_test":
            d_obj, _ = rasterize(K, width, height, [(vc, m.faces)])
            visib = gti.visib_mask_depth_test(depth_mm, d_obj, K, delta_mm)
        else:
            visib = index == fruit_index(g)
        out.append(Instance(obj_id, R, t, gti.image_silhouette(canvas, pad, visib), visib,
                            gti.calc_gt_info(canvas, pad, visib, depth_mm)))
    return out


def label_poses(K, width: int, height: int, poses, models):
    """The real-image path's passes: the labelled fruit rasterised at their poses (no other surface is
    known). -> (depth_mm (H,W), index (H,W)) in the renderer's conventions (:mod:`hwangmod.scene.index_pass`)."""
    meshes = [(transform(R, t, models[o].vertices), models[o].faces) for o, R, t in poses]
    return rasterize(K, width, height, meshes, ids=[fruit_index(g) for g in range(len(poses))])
