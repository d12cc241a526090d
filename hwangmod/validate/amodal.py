"""Pixel checks against the model re-rasterised at its GT pose (models/, the renderer's mesh).

For each instance the model is rasterised once on the BOP toolkit's 3W x 3H canvas (image pixel (0, 0)
is canvas pixel (W, H)), but only over the projected box of the model plus a 2 px margin, clipped to the
canvas. The rasteriser is the validator's own (:mod:`hwangmod.validate.zbuffer`, in C, with the scanline
one of :mod:`hwangmod.validate.spans` as its twin and fallback) and so is its camera (``spans.project``):
the convention of :mod:`hwangmod.core.raster` (OpenCV pixel centres; the test suite checks that all three
agree pixel for pixel), an independent computation of what the writer produced with it, and fast enough
for every image (the writer's barycentric rasteriser costs ~10 ms per 640x480 fruit). That one raster (silhouette and
planar depth, mm) feeds every rule here; the box is derived here, from the projected vertices.

Rules and their tolerances (all measured on clean data of every preset: volume, canopy, single, sequences,
depth-test visibility, raster and Cycles engines, depth_scale 1 and 0.1 mm):

* **amodal mask** (``mask/``): every set pixel lies within 1 px (8-neighbourhood) of the re-raster, and
  every re-raster pixel more than 1 px inside its edge is set. This 1 px edge tolerance absorbs a renderer's
  index pass that differs from the rasteriser at silhouette edges (Cycles) and the toolkit's half-pixel
  shift (BOP pitfall 11); a mask dilated or eroded by 2 px or more, or one of a wrong pose, is caught.
  The finding states the IoU with the re-raster (in the image) and the off-band pixel counts.
* **px_count_all at the border**: for a mask that touches the image border,
  ``px_count_all - |mask|`` must equal the re-raster's canvas pixels outside the image, within the same
  1 px tolerance (between its 1 px erosion's and 1 px dilation's counts outside the image).
* **visible pixels agree with depth** (``depth/``, the exact depth; ``depth_noisy/`` is never read): at
  visible pixels with valid depth where the re-raster covers the object, ``|depth - model depth| <= tol``
  with ``tol = depth_tol + depth_scale / 2`` (quantisation), or the scene is in front of the model by no
  more than the toolkit's depth-test delta (:data:`DEPTH_TEST_DELTA_MM`, 15 mm; datasets labelled by the
  toolkit's depth test count such pixels as visible). At least :data:`MIN_AGREE` of them must agree.
  When the image's visible pixels disagree as a whole (their median error exceeds ``tol``) the depth file
  is named (depth_scale or pose wrong); otherwise the instance's mask_visib is (occluded pixels marked
  visible).
* **too-small visible mask**: pixels of the amodal mask that no instance's mask_visib claims, where the
  scene depth equals the model's own depth within ``tol`` (the camera sees this object there), may number
  at most ``max(MISSED_MIN_PX, MISSED_FRACT * visible pixels)``; leaves lying on a fruit give a few such
  pixels on clean data.
* **pixels visible for two instances**: none in hwangmod's datasets (visibility from the instance
  pass). Other tools' masks come from the toolkit's depth test, which marks a pixel visible for every
  model within its delta of the scene, so two touching objects may share edge pixels: allowed where both
  re-rasters cover the pixel (within 1 px) and each lies at most :data:`DEPTH_TEST_DELTA_MM` (+ ``tol``)
  behind the scene's depth (the toolkit's own rule), up to ``max(SHARED_MIN_PX, SHARED_MAX_FRACT x the smaller mask)`` pixels (one note per
  split); a larger or unexplained overlap is an error everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hwangmod.validate.context import ImageContext, Instance, ModelData
from hwangmod.validate.spans import project, to_camera
from hwangmod.validate.zbuffer import raster_box

NEAR_MM = 1e-6  # camera-frame z a vertex must exceed (the rasteriser's ``near``)
MARGIN_PX = 2  # raster box margin beyond the projected vertices: room for the 1 px dilation
EDGE_TOL_PX = 1  # amodal edge tolerance (8-neighbourhood)
AMODAL_MAX_OFF = 0  # pixels allowed beyond the 1 px edge band
DEPTH_TEST_DELTA_MM = 15.0  # the toolkit's visibility delta: a scene this much in front may still be "visible"
MIN_AGREE = 0.95  # share of visible pixels whose depth must agree with the model
DEPTH_MIN_PX = 20  # fewer comparable visible pixels: the depth rule says nothing
MISSED_MIN_PX = 10  # too-small visible mask: seen-but-not-visible pixels always allowed
MISSED_FRACT = 0.02  # ... and this share of the visible pixels
SHARED_MIN_PX = 10  # other tools' datasets: pixels two mask_visib may share (the toolkit's depth test) ...
SHARED_MAX_FRACT = 0.25  # ... or this share of the smaller of the two masks, whichever is more
_K3 = np.ones((3, 3), np.uint8)


@dataclass
class ModelRaster:
    """The model of one instance rasterised at its GT pose over ``box`` (image coordinates, inclusive,
    within the canvas ``[-W, 2W-1] x [-H, 2H-1]``); ``sil`` / ``depth`` (mm, 0 = empty) are box-sized."""

    box: tuple[int, int, int, int] | None  # (x0, y0, x1, y1); None: nothing projects into the canvas
    sil: np.ndarray
    depth: np.ndarray
    img: tuple[slice, slice] | None  # the image part of the box, as slices into the box arrays
    img_at: tuple[slice, slice] | None  # ... and the same pixels as slices into image-sized arrays
    mask_agrees: bool = True  # set by check_amodal: the mask matches (else the depth rules stay silent)

    @property
    def canvas_count(self) -> int:
        return int(np.count_nonzero(self.sil))


def model_raster(ic: ImageContext, inst: Instance, md: ModelData) -> ModelRaster:
    """Rasterise the instance's model (mm, model frame) at its GT pose over its projected box."""
    W, H = ic.size
    R, t = np.asarray(inst.gt["cam_R_m2c"], float), np.asarray(inst.gt["cam_t_m2c"], float).ravel()
    uv, z = project(ic.K, to_camera(R, t, md.vertices))  # the validator's own camera, not the writer's
    front = z > NEAR_MM
    empty = ModelRaster(None, np.zeros((0, 0), bool), np.zeros((0, 0)), None, None)
    if not front.any():
        return empty
    u, v = uv[front, 0], uv[front, 1]
    x0, x1 = max(int(np.floor(u.min())) - MARGIN_PX, -W), min(int(np.ceil(u.max())) + MARGIN_PX, 2 * W - 1)
    y0, y1 = max(int(np.floor(v.min())) - MARGIN_PX, -H), min(int(np.ceil(v.max())) + MARGIN_PX, 2 * H - 1)
    if x1 < x0 or y1 < y0:
        return empty
    faces = md.faces
    if md.orientation:
        # a closed mesh: draw the camera-facing faces only (the camera sits at -R^T t in the model frame)
        faces = faces[md.orientation * (md.face_offsets + md.face_normals @ (R.T @ t)) < 0]
    depth = raster_box(uv - (x0, y0), z, faces, x1 - x0 + 1, y1 - y0 + 1, NEAR_MM)
    ix0, iy0, ix1, iy1 = max(x0, 0), max(y0, 0), min(x1, W - 1), min(y1, H - 1)
    img = img_at = None
    if ix1 >= ix0 and iy1 >= iy0:
        img = (slice(iy0 - y0, iy1 - y0 + 1), slice(ix0 - x0, ix1 - x0 + 1))
        img_at = (slice(iy0, iy1 + 1), slice(ix0, ix1 + 1))
    return ModelRaster((x0, y0, x1, y1), depth > 0, depth, img, img_at)


def _grow(sil: np.ndarray, dilate: bool) -> np.ndarray:
    """1 px (3 x 3) dilation or erosion; the box's edge neither grows nor erodes (OpenCV's default border)."""
    u8 = sil.view(np.uint8)
    return (cv2.dilate(u8, _K3) if dilate else cv2.erode(u8, _K3)).view(bool)


def check_amodal(ic: ImageContext, inst: Instance, mr: ModelRaster) -> tuple[int, int, int] | None:
    """mask/ against the re-raster with 1 px edge tolerance; -> (outside-image count of the 1 px erosion,
    of the re-raster, of the 1 px dilation) for the px_count_all check, None when there is no raster."""
    M = inst.mask
    n_m = int(np.count_nonzero(M))
    if mr.box is None:
        if n_m:
            ic.sink.error(inst.mask_path, f"mask has {n_m} pixels but the model at the GT pose projects nowhere "
                                          "near the image (pose, units or axes wrong?)")
        return None
    dil, ero = _grow(mr.sil, True), _grow(mr.sil, False)
    if mr.img is None:
        m_in = r_in = d_in = e_in = np.zeros((0, 0), bool)
    else:
        m_in, r_in, d_in, e_in = M[mr.img_at], mr.sil[mr.img], dil[mr.img], ero[mr.img]
    n_in = int(np.count_nonzero(m_in))
    plus = int(np.count_nonzero(m_in & ~d_in)) + (n_m - n_in)  # mask pixels outside the box are off too
    minus = int(np.count_nonzero(e_in & ~m_in))
    if plus + minus > AMODAL_MAX_OFF:
        mr.mask_agrees = False
        inter = int(np.count_nonzero(m_in & r_in))
        union = n_m + int(np.count_nonzero(r_in)) - inter
        iou = inter / union if union else 1.0
        ic.sink.error(inst.mask_path, f"mask differs from the model re-rasterised at the GT pose (IoU {iou:.3f}): "
                                      f"{plus} pixels set and {minus} unset more than {EDGE_TOL_PX} px from its edge")

    def outside(a, a_in):
        return int(np.count_nonzero(a)) - int(np.count_nonzero(a_in))

    return outside(ero, e_in), outside(mr.sil, r_in), outside(dil, d_in)


def check_px_count_all_border(ic: ImageContext, inst: Instance, out: tuple[int, int, int]) -> bool:
    """px_count_all of a mask touching the border: |mask| + the re-raster's canvas pixels beyond the image,
    within 1 px. -> whether it was judged (False: nothing of the model lies beyond the image)."""
    lo, exact, hi = out
    if hi == 0:
        return False
    n_m = int(np.count_nonzero(inst.mask))
    pa = inst.info["px_count_all"]
    if not n_m + lo <= pa <= n_m + hi:
        ic.sink.error(ic.sl.scene_gt_info, f"image {ic.im_id} gt {inst.gt_id}: px_count_all is {pa} but the mask's "
                                           f"{n_m} pixels plus the model's {exact} beyond the image border give "
                                           f"{n_m + exact} (1 px tolerance: {n_m + lo}..{n_m + hi})")
    return True


def depth_tolerance(ic: ImageContext) -> float:
    """Per-pixel depth tolerance (mm): the run's ``depth_tol`` plus half a depth quantisation step."""
    return ic.scene.run.depth_tol + 0.5 * float(ic.scene.cams[ic.im_id]["depth_scale"])


@dataclass
class DepthStats:
    """Visible pixels of one instance compared with its model depth (mm)."""

    n: int  # comparable pixels (visible, valid depth, covered by the re-raster)
    agree: int
    err: np.ndarray  # scene - model at those pixels


def visible_depth(ic: ImageContext, inst: Instance, mr: ModelRaster, tol: float) -> DepthStats | None:
    """Per-pixel agreement of the visible pixels with the model's depth; None without comparable pixels
    (or when the mask already disagrees with the re-raster: the pose or mask is then reported)."""
    if mr.img is None or inst.box_visib is None or not mr.mask_agrees:
        return None
    dz = ic.depth_mm[mr.img_at]
    sel = inst.visib[mr.img_at] & mr.sil[mr.img] & (ic.depth_raw[mr.img_at] > 0)
    err = dz[sel] - mr.depth[mr.img][sel]
    agree = (err <= tol) & (err >= -max(tol, DEPTH_TEST_DELTA_MM))
    return DepthStats(int(err.size), int(np.count_nonzero(agree)), err)


def report_depth(ic: ImageContext, stats: list[tuple[Instance, DepthStats]], tol: float) -> None:
    """One finding per instance whose visible pixels disagree with depth, or one on the depth file when
    the image disagrees as a whole (its median |error| exceeds ``tol``)."""
    judged = [(i, s) for i, s in stats if s.n >= DEPTH_MIN_PX]
    bad = [(i, s) for i, s in judged if s.agree < MIN_AGREE * s.n]
    if not bad:
        return
    med = float(np.median(np.abs(np.concatenate([s.err for _, s in judged]))))
    if med > tol:
        ids = ", ".join(str(i.gt_id) for i, _ in bad)
        ic.sink.error(ic.depth_path, f"gt {ids}: depth at visible pixels differs from the model at the GT pose by "
                                     f"{med:.1f} mm (median over the image; tolerance {tol:g} mm; depth_scale or "
                                     "pose wrong?)")
        return
    for inst, s in bad:
        ic.sink.error(inst.visib_path, f"only {s.agree} of {s.n} visible pixels ({100 * s.agree / s.n:.1f}%, need "
                                       f"{100 * MIN_AGREE:g}%) have the model's depth within {tol:g} mm "
                                       "(occluded pixels marked visible?)")


def visible_owner(ic: ImageContext, insts: list[Instance], rasters: dict | None = None) -> np.ndarray:
    """(H, W) int16: gt_id + 1 of the instance whose mask_visib claims each pixel (0: none); reports every
    mask_visib that claims a pixel an earlier instance already claims. hwangmod's datasets allow none;
    other tools' allow the pixels the toolkit's depth test cannot separate (:func:`shared_by_depth_test`,
    tallied as ``shared_visib``), given the instances' re-rasters ``rasters`` {gt_id: ModelRaster}."""
    W, H = ic.size
    owner = np.zeros((H, W), np.int16)
    by_gt = {i.gt_id: i for i in insts}
    for inst in insts:
        if inst.box_visib is None:
            continue
        x1, y1, x2, y2 = inst.box_visib
        o, v = owner[y1:y2 + 1, x1:x2 + 1], inst.visib[y1:y2 + 1, x1:x2 + 1]
        clash = v & (o > 0)
        if clash.any():
            bad = []
            for g in np.unique(o[clash]):
                other, sel = by_gt[int(g) - 1], clash & (o == g)
                n = int(np.count_nonzero(sel))
                if not ic.scene.run.exact and shared_by_depth_test(ic, inst, other, sel, (x1, y1), rasters or {}):
                    ic.sink.tally("shared_visib", n, n, f"{ic.sink.rel(inst.visib_path)} and {other.visib_path.name}")
                    ic.sink.tally("shared_visib_pairs")
                else:
                    bad.append((other, n))
            if bad:
                names = ", ".join(other.visib_path.name for other, _ in bad)
                ic.sink.error(inst.visib_path, f"{sum(n for _, n in bad)} visible pixels are also visible in "
                                               f"{names} (a pixel is visible for one instance at most"
                                               + ("" if ic.scene.run.exact else
                                                  f"; beyond the toolkit's depth-test delta {DEPTH_TEST_DELTA_MM:g} mm "
                                                  f"or over {100 * SHARED_MAX_FRACT:g}% of a mask")
                                               + ")")
        o[v & (o == 0)] = inst.gt_id + 1
    return owner


def _depth_at(mr: ModelRaster | None, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The re-raster's depth (mm) at image pixels (xs, ys), each the nearest surface within 1 px (the
    toolkit's half-pixel shift moves silhouette edges by up to a pixel); 0 where it has none."""
    out = np.zeros(xs.shape, np.float64)
    if mr is None or mr.box is None:
        return out
    x0, y0, x1, y1 = mr.box
    inside = (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)
    d = np.where(mr.depth > 0, mr.depth, np.inf).astype(np.float32)
    near = cv2.erode(d, _K3)
    out[inside] = near[ys[inside] - y0, xs[inside] - x0]
    out[~np.isfinite(out)] = 0.0
    return out


def shared_by_depth_test(ic: ImageContext, a: Instance, b: Instance, sel: np.ndarray, at: tuple[int, int],
                         rasters: dict) -> bool:
    """Whether the pixels ``sel`` (a crop of the image at ``at`` = (x, y)) that ``a`` and ``b`` both mark
    visible are what the toolkit's depth test gives: both models cover each of them (within 1 px) and
    each lies at most :data:`DEPTH_TEST_DELTA_MM` (+ the depth tolerance) behind the scene's depth there
    (or the depth is missing; without depth/: the two within the delta of each other), and they are at
    most ``max(SHARED_MIN_PX, SHARED_MAX_FRACT x the smaller mask_visib)`` pixels."""
    ys, xs = np.nonzero(sel)
    xs, ys = xs + at[0], ys + at[1]
    n = xs.size
    smaller = min(int(np.count_nonzero(a.visib)), int(np.count_nonzero(b.visib)))
    if n > max(SHARED_MIN_PX, SHARED_MAX_FRACT * smaller):
        return False
    da, db = _depth_at(rasters.get(a.gt_id), xs, ys), _depth_at(rasters.get(b.gt_id), xs, ys)
    delta = DEPTH_TEST_DELTA_MM + depth_tolerance(ic)
    covered = (da > 0) & (db > 0)
    if ic.depth_mm is None:
        return bool(np.all(covered & (np.abs(da - db) <= delta)))
    scene = ic.depth_mm[ys, xs]  # the toolkit's rule itself: each model within delta of the scene (or no depth)
    return bool(np.all(covered & (((da - scene <= delta) & (db - scene <= delta)) | (scene == 0))))


def check_missed(ic: ImageContext, inst: Instance, mr: ModelRaster, owner: np.ndarray, tol: float) -> None:
    """Too-small mask_visib: amodal pixels no instance claims where the scene depth is this model's own."""
    if mr.img is None or not mr.mask_agrees:
        return
    sel = inst.mask[mr.img_at] & mr.sil[mr.img] & (owner[mr.img_at] == 0) & (ic.depth_raw[mr.img_at] > 0)
    if not sel.any():
        return
    err = ic.depth_mm[mr.img_at][sel] - mr.depth[mr.img][sel]
    n_missed = int(np.count_nonzero(np.abs(err) <= tol))
    n_v = int(np.count_nonzero(inst.visib))
    allowed = max(MISSED_MIN_PX, int(MISSED_FRACT * n_v))
    if n_missed > allowed:
        ic.sink.error(inst.visib_path, f"{n_missed} pixels of the mask are not visible although the depth there is "
                                       f"the model's own within {tol:g} mm (mask_visib too small; allowed "
                                       f"{allowed})")
