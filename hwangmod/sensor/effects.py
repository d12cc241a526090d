"""Camera effects on the rendered RGB (numpy/OpenCV, no bpy): the job's ``[effects]`` section.

Every effect is off by default, so a job without ``[effects]`` writes exactly today's bytes. Effects change
the RGB only: labels (masks, depth, poses) stay the exact pinhole labels of the label/index pass.

All effects work on **linear** RGB (float32, 1.0 = sensor saturation / white), in this order, which
follows the light through the camera:

1. ``depth_of_field``: thin-lens defocus from the (planar, mm) depth pass. The signed circle of confusion
   diameter in px is ``c(z) = A * (1 - z_f / z)`` with ``A = f * fx / (N * (z_f - f))`` (``f`` focal length
   mm, ``N`` f-number, ``z_f`` focus distance mm, ``fx`` px; the pixel pitch is ``f / fx``), ``c(inf) = A``
   for pixels without a surface. A layered gather blur: pixels are binned by c (layer diameters 0.5 px
   apart, 15 % apart above 3.3 px), each layer is blurred with a disc of its diameter (colour normalised by
   the blurred coverage, so a layer never gathers colour from other layers; a layer of 1 px or less stays
   sharp) and the layers are composited far to near. A sharp foreground
   therefore never smears over a blurred background, a blurred foreground does spread over what is behind.
   Defaults are the D435/D435i colour camera (fixed focus): f = 1.88 mm, f/2.0, focused at 500 mm (an
   assumption; Intel does not publish the focus distance). At 640x480 that gives A = 1.16 px: defocus is
   small, as the real camera's is (1.2 px at infinity, 2.7 px at 150 mm).
2. ``motion_blur`` (only in ``[sequence]`` scenes): the camera moves during the exposure, which spans
   ``shutter`` (a fraction of the frame interval) centred on the frame. The camera's motion per frame
   interval is the relative pose to the next frame (the last frame: the inverse of the motion to the
   previous one). Every pixel is back-projected with the depth pass (no surface: a point at infinity),
   moved to the poses at the start and the end of the exposure and re-projected; the image is the average
   of backward warps along that image motion (one sample per px of motion, 2..32 samples, at the
   midpoints of equal slices of the exposure).
3. ``vignetting``: natural cos^4 falloff about the principal point, ``V = cos^4(atan(r / f_v))``, with
   ``f_v`` chosen so that the image corner farthest from the principal point keeps ``1 - corner``.
4. ``exposure``: a gain of ``2 ** ev``.
5. ``noise``: Poisson-Gaussian sensor noise (Foi et al. 2008) in normalised sensor units, the signal
   being ``I * full_well_e`` electrons: variance ``a * I + b`` with ``a = 1 / full_well_e`` (shot noise)
   and ``b = (read_noise_e / full_well_e) ** 2`` (read noise). The shot noise is drawn as its Gaussian
   approximation N(0, a * I) (exact Poisson draws cost 4x more and differ below ~20 electrons only).
   ``full_well_e`` is the effective electron count at saturation for the gain in use (a higher analogue
   gain = fewer electrons = more noise).
6. ``white_balance``: per-channel gains (R, 1, B) applied after the sensor, as an ISP does.

The processed image is quantised by :func:`hwangmod.render.exr.linear_to_srgb8` (clip, sRGB, 8 bit) and
written as a JPEG whose quality is drawn per image from ``jpeg_quality`` when ``jpeg`` is on (else the
writer's fixed quality).

Per image, :func:`sample_effects` draws the parameters (a plain JSON-able dict, recorded in the SceneSpec's
``view["effects"]``) from the scene's ``camera_effects`` stream; :func:`apply_effects` is deterministic
given them (the noise is seeded by ``params["noise_seed"]``).
"""

from __future__ import annotations

import cv2
import numpy as np

from hwangmod.core import exact
from hwangmod.core.config import Field as F
from hwangmod.core.config import non_negative, positive, unit_interval
from hwangmod.core.errors import SpecError

D435_COLOUR_FOCAL_MM = 1.88
D435_COLOUR_F_NUMBER = 2.0
D435_COLOUR_FOCUS_MM = 500.0
COC_STEP_PX = 0.5  # DoF layers: diameters 0, 0.5, 1, ... px, then 15 % apart
MAX_COC_PX = 64.0
MAX_MOTION_SAMPLES = 32


def _within(lo, hi):
    def check(v):
        vals = v if isinstance(v, list) else [v]
        return None if all(lo <= x <= hi for x in vals) else f"must be within {lo}..{hi}"
    return check


def _below_one(v):
    return None if all(0 <= x < 1 for x in v) else "must be within 0..1 (1 excluded)"


SCHEMA = {
    "noise": F(bool, False),
    "full_well_e": F("range", [2000.0, 8000.0], positive),  # electrons at saturation (I = 1)
    "read_noise_e": F("range", [2.0, 6.0], non_negative),  # electrons, std
    "exposure": F(bool, False),
    "exposure_ev": F("range", [-0.7, 0.7], _within(-4.0, 4.0)),
    "white_balance": F(bool, False),
    "wb_gain": F("range", [0.9, 1.1], _within(0.5, 2.0)),  # R and B gains (drawn independently), G = 1
    "vignetting": F(bool, False),
    "vignetting_corner": F("range", [0.1, 0.3], _below_one),  # light lost at the farthest corner
    "depth_of_field": F(bool, False),
    "focal_length_mm": F(float, D435_COLOUR_FOCAL_MM, positive),
    "f_number": F(float, D435_COLOUR_F_NUMBER, positive),
    "focus_mm": F(float, D435_COLOUR_FOCUS_MM, positive),
    "motion_blur": F(bool, False),
    "shutter": F("range", [0.05, 0.3], unit_interval),  # exposure time / frame interval
    "jpeg": F(bool, False),
    "jpeg_quality": F("range", [70.0, 95.0], _within(1, 100)),
}

SWITCHES = ("noise", "exposure", "white_balance", "vignetting", "depth_of_field", "motion_blur", "jpeg")


def check_config(cfg: dict, path=None) -> None:
    """Cross-key checks of a validated ``[effects]`` table (SpecError naming the key)."""
    if cfg["focus_mm"] <= cfg["focal_length_mm"]:
        raise SpecError(f"must be greater than focal_length_mm ({cfg['focal_length_mm']}), got {cfg['focus_mm']}",
                        path, "effects.focus_mm")
    q = cfg["jpeg_quality"]
    if not all(float(x).is_integer() for x in q):
        raise SpecError(f"must be whole numbers, got {q!r}", path, "effects.jpeg_quality")


def enabled(cfg: dict | None) -> bool:
    """Whether any effect is switched on."""
    return bool(cfg) and any(cfg.get(s) for s in SWITCHES)


def _u(rng, pair) -> float:
    return float(rng.uniform(pair[0], pair[1])) if pair[1] > pair[0] else float(pair[0])


def sample_effects(cfg: dict, rng: np.random.Generator, sequence: bool = False) -> dict:
    """One image's effect parameters (plain JSON-able) from the ``camera_effects`` generator. Only the
    effects that are on draw, in a fixed order; motion blur only when ``sequence`` (a [sequence] scene)."""
    p: dict = {}
    if cfg.get("depth_of_field"):
        p["dof"] = {"focal_length_mm": cfg["focal_length_mm"], "f_number": cfg["f_number"], "focus_mm": cfg["focus_mm"]}
    if cfg.get("motion_blur") and sequence:
        p["shutter"] = _u(rng, cfg["shutter"])
    if cfg.get("vignetting"):
        p["vignetting_corner"] = _u(rng, cfg["vignetting_corner"])
    if cfg.get("exposure"):
        p["exposure_ev"] = _u(rng, cfg["exposure_ev"])
    if cfg.get("noise"):
        p["full_well_e"] = _u(rng, cfg["full_well_e"])
        p["read_noise_e"] = _u(rng, cfg["read_noise_e"])
        p["noise_seed"] = int(rng.integers(2**31))
    if cfg.get("white_balance"):
        p["wb_gains"] = [_u(rng, cfg["wb_gain"]), 1.0, _u(rng, cfg["wb_gain"])]
    if cfg.get("jpeg"):
        q = cfg["jpeg_quality"]
        p["jpeg_quality"] = int(rng.integers(int(q[0]), int(q[1]) + 1))
    return p


def apply_effects(rgb_linear: np.ndarray, depth_mm: np.ndarray, params: dict, K, motion=None) -> np.ndarray:
    """Linear RGB (H, W, 3) -> linear RGB float32 with the effects in ``params`` (see the module docstring).

    ``depth_mm``: planar depth (H, W), 0 = no surface; ``K``: OpenCV intrinsics (px); ``motion``: the
    camera's motion per frame interval as (R, t_mm) mapping this frame's camera coordinates to the next
    frame's (only used with ``params["shutter"]``). Not clipped: quantisation clips.
    """
    img = np.asarray(rgb_linear, np.float32)
    K = np.asarray(K, float)
    if "dof" in params:
        d = params["dof"]
        img = depth_of_field(img, depth_mm, K[0, 0], d["focal_length_mm"], d["f_number"], d["focus_mm"])
    if "shutter" in params and motion is not None:
        img = motion_blur(img, depth_mm, K, motion[0], motion[1], params["shutter"])
    gain = np.float32(exact.power(2.0, params.get("exposure_ev", 0.0)))
    if "vignetting_corner" in params:
        img = img * (vignetting_map(img.shape[1], img.shape[0], K, params["vignetting_corner"]) * gain)[..., None]
    elif gain != 1:
        img = img * gain
    if "full_well_e" in params:
        img = sensor_noise(img, params["full_well_e"], params["read_noise_e"],
                           np.random.default_rng(params["noise_seed"]))
    if "wb_gains" in params:
        img = img * np.asarray(params["wb_gains"], np.float32)
    return np.ascontiguousarray(img, np.float32)


# --- noise, vignetting -------------------------------------------------------------------------------------

def noise_model(full_well_e: float, read_noise_e: float) -> tuple[float, float]:
    """(a, b) of the Poisson-Gaussian model var(I) = a * I + b in normalised units."""
    return 1.0 / full_well_e, (read_noise_e / full_well_e) ** 2


def sensor_noise(img: np.ndarray, full_well_e: float, read_noise_e: float, rng: np.random.Generator) -> np.ndarray:
    """I + N(0, a * max(I, 0) + b) per pixel and channel (float32)."""
    a, b = noise_model(full_well_e, read_noise_e)
    std = np.sqrt(np.maximum(img, 0) * np.float32(a) + np.float32(b))
    return img + std * rng.standard_normal(img.shape, dtype=np.float32)


def vignetting_map(width: int, height: int, K, corner: float) -> np.ndarray:
    """cos^4 falloff (H, W) float32: 1 at the principal point, ``1 - corner`` at the farthest corner."""
    K = np.asarray(K, float)
    cx, cy = K[0, 2], K[1, 2]
    if corner <= 0:
        return np.ones((height, width), np.float32)
    r_max = max(np.hypot(x - cx, y - cy) for x in (0, width - 1) for y in (0, height - 1))
    c = np.sqrt(np.sqrt(1.0 - corner))  # cos(theta_c) at the corner: cos^4 = 1 - corner
    f_v = r_max * c / np.sqrt((1.0 - c) * (1.0 + c))  # r_max / tan(theta_c)
    x = ((np.arange(width) - cx) / f_v) ** 2
    y = ((np.arange(height) - cy) / f_v) ** 2
    # cos^2(theta) = 1 / (1 + tan^2(theta))
    return (1.0 / (1.0 + y[:, None] + x[None, :]) ** 2).astype(np.float32)


# --- depth of field ------------------------------------------------------------------------------------------

def coc_px(depth_mm: np.ndarray, fx: float, focal_length_mm: float, f_number: float, focus_mm: float) -> np.ndarray:
    """Signed circle-of-confusion diameter (px): > 0 behind the focus plane, < 0 in front; depth 0 = infinity."""
    A = focal_length_mm * fx / (f_number * (focus_mm - focal_length_mm))
    z = np.asarray(depth_mm, np.float64)
    inv = np.where(z > 0, 1.0 / np.where(z > 0, z, 1.0), 0.0)
    return np.clip(A * (1.0 - focus_mm * inv), -MAX_COC_PX, MAX_COC_PX)


def disc_kernel(diameter: float) -> np.ndarray:
    """A normalised disc of ``diameter`` px, anti-aliased by 8x8 supersampling of each kernel pixel."""
    r = diameter / 2.0
    n = int(np.ceil(r - 0.5))
    s = (np.arange(8) + 0.5) / 8 - 0.5
    o = np.arange(-n, n + 1)
    xs = (o[:, None] + s[None, :]).ravel()
    inside = (xs[:, None] ** 2 + xs[None, :] ** 2) <= r * r
    k = inside.reshape(2 * n + 1, 8, 2 * n + 1, 8).mean(axis=(1, 3)).astype(np.float32)
    return k / k.sum()


def coc_levels(max_px: float = MAX_COC_PX) -> np.ndarray:
    """The layer diameters (px) of the DoF blur: 0, then steps of max(COC_STEP_PX, 15 % of the diameter)."""
    d = [0.0]
    while d[-1] < max_px:
        d.append(d[-1] + max(COC_STEP_PX, 0.15 * d[-1]))
    return np.array(d)


def depth_of_field(img: np.ndarray, depth_mm: np.ndarray, fx: float, focal_length_mm: float, f_number: float,
                   focus_mm: float) -> np.ndarray:
    """Layered gather blur by the thin-lens circle of confusion (see the module docstring). A layer of
    diameter <= 1 px is copied as it is; each blurred layer is filtered in its bounding box only."""
    c = coc_px(depth_mm, fx, focal_length_mm, f_number, focus_mm)
    diam = coc_levels()
    idx = np.searchsorted((diam[1:] + diam[:-1]) / 2, np.abs(c))  # nearest layer diameter
    key = np.where(c < 0, -idx, idx).astype(np.int32)
    levels = np.unique(key)
    if all(diam[abs(lv)] <= 1.0 for lv in levels):
        return img.copy()
    H, W = key.shape
    out = np.zeros_like(img)
    for lv in levels[::-1]:  # far (large positive c) to near (large negative c)
        sel = key == lv
        d = diam[abs(int(lv))]
        if d <= 1.0:  # a disc of 1 px or less covers the pixel itself only
            out[sel] = img[sel]
            continue
        k = disc_kernel(d)
        n = k.shape[0] // 2 + 1
        ys, xs = np.nonzero(sel.any(1))[0], np.nonzero(sel.any(0))[0]
        y0, y1, x0, x1 = max(ys[0] - n, 0), min(ys[-1] + n + 1, H), max(xs[0] - n, 0), min(xs[-1] + n + 1, W)
        m = sel[y0:y1, x0:x1].astype(np.float32)
        pre = np.concatenate([img[y0:y1, x0:x1] * m[..., None], m[..., None]], axis=-1)
        blur = cv2.filter2D(pre, -1, k, borderType=cv2.BORDER_REFLECT)
        a = np.maximum(np.clip(blur[..., 3:], 0.0, 1.0), m[..., None])  # the layer's own pixels: fully covered
        col = blur[..., :3] / np.maximum(blur[..., 3:], 1e-6)
        o = out[y0:y1, x0:x1]
        out[y0:y1, x0:x1] = col * a + o * (1.0 - a)
    return out


# --- motion blur ---------------------------------------------------------------------------------------------

def frame_motion(views: list, i: int):
    """The camera's motion per frame interval at frame ``i`` of a sequence's views (R_w2c, t_w2c mm):
    (R, t) mapping frame i's camera coordinates to frame i+1's; the last frame continues the motion from
    its previous frame. None for a single frame."""
    if len(views) < 2:
        return None

    def rel(a, b):  # camera a -> camera b
        Ra, ta = np.asarray(views[a]["R_w2c"], float), np.asarray(views[a]["t_w2c"], float)
        Rb, tb = np.asarray(views[b]["R_w2c"], float), np.asarray(views[b]["t_w2c"], float)
        R = exact.mm(Rb, Ra.T)
        return R, tb - exact.mm(R, ta)

    if i + 1 < len(views):
        return rel(i, i + 1)
    R, t = rel(i, i - 1)
    return R.T, -exact.mm(R.T, t)


def _rot_fraction(R: np.ndarray, s: float) -> np.ndarray:
    """R ** s (axis-angle scaled by s), s may be negative."""
    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    return cv2.Rodrigues(rvec * s)[0]


def image_motion(depth_mm: np.ndarray, K, R: np.ndarray, t: np.ndarray, s: float) -> np.ndarray:
    """(H, W, 2) px displacement of every pixel's scene point when the camera moves by the fraction ``s``
    of the motion (R, t) (depth 0 = a point at infinity, moved by the rotation only)."""
    K = np.asarray(K, float)
    H, W = depth_mm.shape
    Rs = _rot_fraction(R, s).astype(np.float32)
    ts = (s * np.asarray(t, float)).astype(np.float32)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    u = np.arange(W, dtype=np.float32)
    v = np.arange(H, dtype=np.float32)
    x = ((u - cx) / fx)[None, :]
    y = ((v - cy) / fy)[:, None]
    z = np.asarray(depth_mm, np.float32)
    fin = z > 0
    zz = np.where(fin, z, np.float32(1.0))
    w = fin.astype(np.float32)  # 1: add the translation, 0: direction only
    X = zz * (Rs[0, 0] * x + Rs[0, 1] * y + Rs[0, 2]) + w * ts[0]
    Y = zz * (Rs[1, 0] * x + Rs[1, 1] * y + Rs[1, 2]) + w * ts[1]
    Z = zz * (Rs[2, 0] * x + Rs[2, 1] * y + Rs[2, 2]) + w * ts[2]
    ok = Z > 1e-3
    Zs = np.where(ok, Z, np.float32(1.0))
    du = np.where(ok, fx * X / Zs + cx - u[None, :], 0.0)
    dv = np.where(ok, fy * Y / Zs + cy - v[:, None], 0.0)
    return np.stack([du, dv], -1).astype(np.float32)


def motion_blur(img: np.ndarray, depth_mm: np.ndarray, K, R: np.ndarray, t: np.ndarray, shutter: float) -> np.ndarray:
    """Average of backward warps along the image motion over the exposure [-shutter/2, +shutter/2]."""
    if shutter <= 0:
        return img.copy()
    f_end = image_motion(depth_mm, K, R, t, shutter / 2.0)
    f_start = image_motion(depth_mm, K, R, t, -shutter / 2.0)
    length = float(np.sqrt(max((f_end ** 2).sum(-1).max(), (f_start ** 2).sum(-1).max()))) * 2.0
    n = int(np.clip(np.ceil(length) + 1, 2, MAX_MOTION_SAMPLES))
    H, W = depth_mm.shape
    grid = np.dstack(np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32)))
    acc = np.zeros_like(img, np.float32)
    src = np.ascontiguousarray(img, np.float32)
    for tau in (np.arange(n) + 0.5) / n * 2.0 - 1.0:  # midpoints of n equal slices of the exposure
        # the image motion is taken piecewise linear in time through 0 (the frame's own pose at its centre)
        f, w = (f_end, float(tau)) if tau >= 0 else (f_start, float(-tau))
        m1, m2 = cv2.convertMaps(cv2.scaleAdd(f, -w, grid), None, cv2.CV_16SC2)  # backward warp: x - flow(x)
        cv2.add(acc, cv2.remap(src, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), dst=acc)
    return acc / np.float32(n)
