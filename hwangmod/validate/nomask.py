"""gt_info of an image whose dataset ships no masks (another tool's dataset without mask/ or mask_visib/,
such as BOP's LM-O test images), checked against each model re-rasterised at its GT pose
(:func:`hwangmod.validate.amodal.model_raster`, the same 3W x 3H canvas and 1 px edge tolerance).

Rules, each with the toolkit's definition (``calc_gt_info.py``) behind it:

* ``px_count_all`` = the model's pixels on the 3W x 3H canvas: between the re-raster eroded and dilated by
  1 px (the toolkit's renderer samples pixels half a pixel away from OpenCV's centres);
* ``bbox_obj`` (when anything is visible): each edge within 1 px of the re-raster's box on the canvas;
  ``[-1, -1, -1, -1]`` exactly when ``px_count_visib`` is 0, and likewise ``bbox_visib``;
* ``bbox_visib`` inside the image and inside ``bbox_obj`` (1 px tolerance);
* ``px_count_visib <= px_count_all``, ``px_count_valid <= px_count_all``,
  ``visib_fract = px_count_visib / px_count_all``.

Without masks nothing says which pixels are visible, so px_count_visib itself and the mask rules are
not checked (the runner's note says so)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from hwangmod.bop.gt_info import NO_BBOX
from hwangmod.validate import amodal
from hwangmod.validate.context import ImageContext

VISIB_TOL = 1e-6
BOX_TOL_PX = 1


def _box(sil: np.ndarray, at: tuple[int, int]) -> list[int] | None:
    """[x0, y0, x1, y1] (inclusive) of a box-sized silhouette placed at ``at`` = (x, y); None if empty."""
    cols, rows = np.flatnonzero(sil.any(axis=0)), np.flatnonzero(sil.any(axis=1))
    if cols.size == 0:
        return None
    return [int(cols[0] + at[0]), int(rows[0] + at[1]), int(cols[-1] + at[0]), int(rows[-1] + at[1])]


def _json_rules(ic: ImageContext, gt_id: int, gi: dict, w: str) -> None:
    f, sink, (W, H) = ic.sl.scene_gt_info, ic.sink, ic.size
    pa, pv, pval = gi["px_count_all"], gi["px_count_visib"], gi["px_count_valid"]
    if pv > pa or pval > pa:
        sink.error(f, f"{w}: px_count_visib {pv} / px_count_valid {pval} exceed px_count_all {pa}")
    vf = pv / pa if pa > 0 else 0.0
    if abs(gi["visib_fract"] - vf) > VISIB_TOL:
        sink.error(f, f"{w}: visib_fract is {gi['visib_fract']:.6f} but px_count_visib / px_count_all = {vf:.6f}")
    for key in ("bbox_obj", "bbox_visib"):
        if (gi[key] == NO_BBOX) != (pv == 0):
            sink.error(f, f"{w}: {key} is {gi[key]} but px_count_visib is {pv} (the toolkit writes "
                          f"{NO_BBOX} exactly when nothing is visible)")
    bv, bo = gi["bbox_visib"], gi["bbox_obj"]
    if pv > 0 and bv != NO_BBOX and bo != NO_BBOX:
        t = BOX_TOL_PX
        inside_img = bv[0] >= 0 and bv[1] >= 0 and bv[0] + bv[2] <= W - 1 and bv[1] + bv[3] <= H - 1
        inside_obj = (bv[0] >= bo[0] - t and bv[1] >= bo[1] - t and bv[0] + bv[2] <= bo[0] + bo[2] + t
                      and bv[1] + bv[3] <= bo[1] + bo[3] + t)
        if not (inside_img and inside_obj):
            sink.error(f, f"{w}: bbox_visib {bv} is not inside the image and bbox_obj {bo}")


def _raster_rules(ic: ImageContext, gi: dict, mr: amodal.ModelRaster, w: str) -> None:
    f, sink = ic.sl.scene_gt_info, ic.sink
    pa = gi["px_count_all"]
    if mr.box is None:
        if pa > 0:
            sink.error(f, f"{w}: px_count_all is {pa} but the model at the GT pose projects nowhere near the "
                          "image (pose, units or axes wrong?)")
        return
    dil, ero = amodal._grow(mr.sil, True), amodal._grow(mr.sil, False)
    lo, hi = int(np.count_nonzero(ero)), int(np.count_nonzero(dil))
    if not lo <= pa <= hi:
        sink.error(f, f"{w}: px_count_all is {pa} but the model re-rasterised at the GT pose covers "
                      f"{mr.canvas_count} pixels (1 px tolerance: {lo}..{hi})")
    bo = gi["bbox_obj"]
    box = _box(mr.sil, mr.box[:2])
    if bo == NO_BBOX or box is None:
        return
    got = [bo[0], bo[1], bo[0] + bo[2], bo[1] + bo[3]]
    if max(abs(a - b) for a, b in zip(got, box)) > BOX_TOL_PX:
        sink.error(f, f"{w}: bbox_obj {bo} (as [x0,y0,x1,y1]: {got}) differs from the model re-rasterised at the "
                      f"GT pose, {box}, by more than {BOX_TOL_PX} px")


def check_image_without_masks(ic: ImageContext) -> int:
    """Every gt_info rule of one image that needs no mask; -> instances checked."""
    sc = ic.scene
    for gt_id, (g, gi) in enumerate(zip(sc.gt[ic.im_id], sc.info[ic.im_id])):
        w = f"image {ic.im_id} gt {gt_id}"
        _json_rules(ic, gt_id, gi, w)
        md = sc.run.models.get(g["obj_id"])
        if md is not None:
            _raster_rules(ic, gi, amodal.model_raster(ic, SimpleNamespace(gt=g), md), w)
    return len(sc.gt[ic.im_id])
