"""Image checks of one image: image sizes and types, mask values, gt_info recomputed from the masks and
the depth PNG, projected model points inside the amodal mask, and (:mod:`hwangmod.validate.amodal`) the
masks, px_count_all and the depth (mm) against the model re-rasterised at its GT pose, no two visible
masks overlapping. Pixel centres at integer coordinates (OpenCV), boxes inclusive."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import images, layout
from hwangmod.bop.gt_info import NO_BBOX
from hwangmod.core import boxes
from hwangmod.core.errors import FormatError
from hwangmod.validate import amodal
from hwangmod.validate.context import ImageContext, Instance, SceneContext
from hwangmod.validate.files import decode_gray_png
from hwangmod.validate.report import Sink
from hwangmod.validate.spans import project, to_camera

PROJ_MIN_INSIDE = 0.98  # share of projected model points that must fall in the (1 px dilated) mask
PROJ_MIN_PIXELS = 30  # smaller masks are not judged by projection (a few pixels cannot say much)
PROJ_MIN_POINTS = 10  # nor are fewer projected points inside the image
FRONT_MM = 1e-3  # camera-frame z (mm) a model point must exceed to be projected
VISIB_TOL = 1e-6


def _crop(a: np.ndarray, box) -> np.ndarray:
    x1, y1, x2, y2 = box
    return a[y1 : y2 + 1, x1 : x2 + 1]


def load_mask_u8(path: Path, sink: Sink, size) -> np.ndarray | None:
    """An 8-bit single-channel PNG of ``size`` (W, H), or None after reporting why not."""
    try:
        data = path.read_bytes()
    except OSError:
        sink.file_error(path, "mask file is missing")
        return None
    im = decode_gray_png(data) if data else None  # hwangmod's own masks, the fast way
    if im is None and data:  # any other PNG (and the diagnosis of a broken one)
        im = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if im is None:
        sink.file_error(path, "not a readable PNG (truncated or wrong format)")
        return None
    if im.dtype != np.uint8 or im.ndim != 2:
        sink.error(path, f"mask must be 8-bit single-channel, got {im.dtype} with shape {im.shape}")
        return None
    if size is not None and (im.shape[1], im.shape[0]) != size:
        sink.error(path, f"size {im.shape[1]}x{im.shape[0]} differs from {layout.CAMERA_JSON} {size[0]}x{size[1]}")
        return None
    return im


def _check_values(im: np.ndarray, box, path, sink: Sink) -> None:
    crop = _crop(im, box) if box is not None else im[:0]
    if np.count_nonzero(crop) != np.count_nonzero(crop == 255):
        sink.error(path, "mask values must be 0 or 255")


def _inside_dilated(mask: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Whether each pixel (u, v) or one of its 8 neighbours is set (u, v at least 1 px inside the image)."""
    hit = np.zeros(u.shape, bool)
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            hit |= mask[v + dv, u + du]
    return hit


def check_gt_info(ic: ImageContext, inst: Instance, border: tuple[int, int, int] | None = None) -> None:
    """px counts, visib_fract, bbox_visib and bbox_obj of one instance against its masks and depth;
    ``border``: the re-raster's pixel counts beyond the image (:func:`amodal.check_amodal`), which judge
    px_count_all of a mask touching the border (without them it can only be checked as >= the mask)."""
    sink, gi, M, V = ic.sink, inst.info, inst.mask, inst.visib
    W, H = ic.size
    w = f"image {ic.im_id} gt {inst.gt_id}"
    bv, bm = inst.box_visib, inst.box
    if bv is not None and np.any(_crop(V, bv) & ~_crop(M, bv)):
        sink.error(inst.visib_path, "mask_visib is not inside mask")
    n_m, n_v = int(np.count_nonzero(M)), int(np.count_nonzero(V))
    f = ic.sl.scene_gt_info
    if gi["px_count_visib"] != n_v:
        sink.error(f, f"{w}: px_count_visib is {gi['px_count_visib']} but mask_visib has {n_v} pixels")
    if ic.depth_raw is None:  # no depth/ (another tool's dataset): px_count_valid cannot be recounted
        n_valid = gi["px_count_valid"]
    else:
        n_valid = int(np.count_nonzero(_crop(M, bm) & (_crop(ic.depth_raw, bm) > 0))) if bm is not None else 0
    if gi["px_count_valid"] != n_valid:
        sink.error(f, f"{w}: px_count_valid is {gi['px_count_valid']} but mask ∩ valid depth has {n_valid} pixels")
    truncated = bm is None or bm[0] == 0 or bm[1] == 0 or bm[2] == W - 1 or bm[3] == H - 1
    if truncated and border is not None and amodal.check_px_count_all_border(ic, inst, border):
        pass
    elif (gi["px_count_all"] != n_m) if not truncated else (gi["px_count_all"] < n_m):
        rel = "at least" if truncated else "exactly"
        sink.error(f, f"{w}: px_count_all is {gi['px_count_all']} but mask has {rel} {n_m} pixels")
    pa = gi["px_count_all"]
    vf = gi["px_count_visib"] / pa if pa > 0 else 0.0
    if abs(gi["visib_fract"] - vf) > VISIB_TOL:
        sink.error(f, f"{w}: visib_fract is {gi['visib_fract']:.6f} but px_count_visib / px_count_all = {vf:.6f}")
    want_bv = list(NO_BBOX) if bv is None else boxes.to_bop_xywh(bv)
    if gi["bbox_visib"] != want_bv:
        sink.error(f, f"{w}: bbox_visib is {gi['bbox_visib']} but mask_visib gives {want_bv}")
    bo = gi["bbox_obj"]
    if n_v == 0:
        if bo != NO_BBOX:
            sink.error(f, f"{w}: bbox_obj is {bo} but nothing is visible (expected {NO_BBOX})")
    elif bo == NO_BBOX or bo[2] < 0 or bo[3] < 0:
        sink.error(f, f"{w}: bbox_obj is {bo} but the instance is visible")
    elif bm is not None:
        # not truncated: bbox_obj is exactly the mask's box; truncated: the mask's box lies inside it
        clipped = [max(bo[0], 0), max(bo[1], 0), min(bo[0] + bo[2], W - 1), min(bo[1] + bo[3], H - 1)]
        inimg = list(bm)
        inside = clipped[0] <= inimg[0] and clipped[1] <= inimg[1] and inimg[2] <= clipped[2] and inimg[3] <= clipped[3]
        if (clipped != inimg) if not truncated else not inside:
            sink.error(f, f"{w}: bbox_obj {bo} (as [x0,y0,x1,y1] in the image: {clipped}) disagrees with the "
                          f"mask's {inimg}")


def check_projection(ic: ImageContext, inst: Instance) -> None:
    """Model points projected at the GT pose fall inside the amodal mask (1 px dilated)."""
    md, M, g = ic.scene.run.models[inst.gt["obj_id"]], inst.mask, inst.gt
    p = to_camera(g["cam_R_m2c"], g["cam_t_m2c"], md.points)  # the validator's own camera (validate/spans.py)
    front = p[:, 2] > FRONT_MM
    if not front.any():
        return
    uv, _ = project(ic.K, p[front])
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    H, W = M.shape
    # one pixel clear of the border: there the true silhouette continues outside the image
    inside = (u >= 1) & (u < W - 1) & (v >= 1) & (v < H - 1)
    if np.count_nonzero(M) < PROJ_MIN_PIXELS or inside.sum() < PROJ_MIN_POINTS:
        # too small to judge at pixel precision; a thin sliver at the border may hold no sampled point (a
        # pose that puts the model elsewhere is found by the re-raster, amodal.check_amodal)
        return
    share = float(_inside_dilated(M, u[inside], v[inside]).mean())
    if share < PROJ_MIN_INSIDE:
        ic.sink.error(inst.mask_path, f"only {100 * share:.0f}% of the projected model points fall inside the mask "
                                      "(pose, units or axes wrong?)")


def _image_context(sc: SceneContext, im_id: int) -> ImageContext | None:
    """Size from camera.json (or the rgb image) and the depth PNG; None after reporting what is wrong."""
    cam, sink, sl = sc.cams[im_id], sc.sink, sc.sl
    size = (sc.run.camera["width"], sc.run.camera["height"]) if sc.run.camera else None
    for kind in sc.photos:  # rgb/ and / or gray/
        path = sl.find_photo(kind, im_id)
        try:
            w, h = images.header_size(path)
            if size is not None and (w, h) != size:
                sink.error(path, f"size {w}x{h} differs from {layout.CAMERA_JSON} {size[0]}x{size[1]}")
            size = size or (w, h)
        except FormatError as exc:
            sink.file_error(exc.path or path, exc.message)
            return None
    dpath = sl.depth(im_id)
    if not sc.has_depth:
        return ImageContext(sc, im_id, cam["cam_K"], size, None, None, dpath)
    try:
        depth_raw = images.load_depth_raw(dpath)
    except FormatError as exc:
        if exc.message.startswith("depth must be"):
            sink.format_error(exc)
        else:
            sink.file_error(exc.path or dpath, exc.message)
        return None
    if (depth_raw.shape[1], depth_raw.shape[0]) != size:
        sink.error(dpath, f"size {depth_raw.shape[1]}x{depth_raw.shape[0]} differs from {size[0]}x{size[1]}")
        return None
    depth_mm = depth_raw.astype(np.float32) * np.float32(cam["depth_scale"])
    return ImageContext(sc, im_id, cam["cam_K"], size, depth_raw, depth_mm, dpath)


def _instance(ic: ImageContext, gt_id: int) -> Instance | None:
    sl, sink, im_id = ic.sl, ic.sink, ic.im_id
    mpath, vpath = sl.mask(im_id, gt_id), sl.mask_visib(im_id, gt_id)
    m8, v8 = load_mask_u8(mpath, sink, ic.size), load_mask_u8(vpath, sink, ic.size)
    if m8 is None or v8 is None:
        return None
    bm, bv = boxes.mask_bbox(m8), boxes.mask_bbox(v8)
    _check_values(m8, bm, mpath, sink)
    _check_values(v8, bv, vpath, sink)
    info = ic.scene.info[im_id][gt_id] if ic.scene.info is not None else None
    return Instance(gt_id, ic.scene.gt[im_id][gt_id], info, m8 > 0, v8 > 0, bm, bv, mpath, vpath)


def check_image(sc: SceneContext, im_id: int) -> tuple[int, list[Instance] | None]:
    """Every pixel check of one image. -> (instances checked, the instances with a non-empty mask_visib
    for the COCO check; None when the image could not be read)."""
    ic = _image_context(sc, im_id)
    if ic is None:
        return 0, None
    if not sc.has_masks:  # another tool's dataset without masks: gt_info against the models themselves
        from hwangmod.validate.nomask import check_image_without_masks

        return (check_image_without_masks(ic) if sc.info is not None else 0), None
    insts = [_instance(ic, g) for g in range(len(sc.gt[im_id]))]
    loaded = [i for i in insts if i is not None]
    rasters = {}
    for inst in loaded:
        md = sc.run.models.get(inst.gt["obj_id"])
        if md is not None:
            rasters[inst.gt_id] = amodal.model_raster(ic, inst, md)
    owner = amodal.visible_owner(ic, loaded, rasters) if len(loaded) == len(insts) else None
    tol = amodal.depth_tolerance(ic)
    depth_stats = []
    for inst in loaded:
        mr = rasters.get(inst.gt_id)
        border = None if mr is None else amodal.check_amodal(ic, inst, mr)
        if inst.info is not None:
            check_gt_info(ic, inst, border)
        if mr is None:
            continue
        if (inst.info["visib_fract"] > 0) if inst.info is not None else inst.box_visib is not None:
            check_projection(ic, inst)
        if ic.depth_raw is None:
            continue
        st = amodal.visible_depth(ic, inst, mr, tol)
        if st is not None:
            depth_stats.append((inst, st))
        if owner is not None:
            amodal.check_missed(ic, inst, mr, owner, tol)
    amodal.report_depth(ic, depth_stats, tol)
    return len(sc.gt[im_id]), [i for i in loaded if i.box_visib is not None]
