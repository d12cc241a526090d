"""What the domain-gap report measures in one image (OpenCV; 8-bit BGR in, plain numbers out).

Colours are OpenCV HSV of 8-bit images: H 0–179 (degrees / 2), S and V 0–255. Hue is circular; hues at or
above :data:`HUE_CUT` (150, i.e. 300°: magenta, rare in orchards) are unwrapped to ``H − 180``, so reds
(H ≈ 175 and H ≈ 2) sit next to each other and the reported hue runs from −30 to 149.

Per image (:func:`measure_image`):

* ``fruit``: the number of fruit (boxes);
* ``box_rel`` per fruit: ``sqrt(w · h / (W · H))``, the box's side relative to the image's (pixel edges);
* ``fruit_hsv`` per fruit: the median H, S, V of its pixels: its mask where there are masks (and
  ``fruit_pixels="masks"``), else the **box-centre patch**, the middle half of the box in x and in y (inside
  the disc of an unoccluded round fruit);
* ``nonfruit``: histograms of H (unwrapped, 180 bins from −30), S, V (256 bins) over the pixels outside every
  fruit mask (outside every box where there are no masks);
* ``grey``: the brightness histogram, 256 bins of OpenCV's grey level (0.299 R + 0.587 G + 0.114 B);
* ``sky``: the sky fraction, the share of the **upper half** of the image (rows ``y < H // 2``) whose pixels
  are sky-coloured — bright (V ≥ :data:`SKY_MIN_V`) and either nearly grey (S ≤ :data:`SKY_MAX_S`: overcast,
  haze) or blue (:data:`SKY_HUE` 90–130, i.e. 180°–260°);
* ``sharpness``: ``log10`` of the variance of the Laplacian of the grey image (``cv2.Laplacian``, 3×3
  4-neighbour kernel; grey levels² before the log, floored at 1e-3);
* ``noise``: the noise estimate σ in grey levels, ``1.4826 · MAD(I ∗ N) / 6`` with Immerkær's kernel
  ``N = [[1, −2, 1], [−2, 4, −2], [1, −2, 1]]`` (it cancels planes and linear ramps; for white Gaussian noise
  of σ its output has standard deviation 6 σ, and the MAD ignores the few pixels on edges).

Images are first scaled to at most ``work_size`` px on their long side (INTER_AREA; masks nearest), so
sharpness and noise compare pixels of a similar scale; boxes are scaled with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

HUE_CUT = 150
HUE_BINS = np.arange(HUE_CUT - 180, HUE_CUT)  # unwrapped hue values, one bin each
SKY_MIN_V = 150
SKY_MAX_S = 40
SKY_HUE = (90, 130)
SHARPNESS_FLOOR = 1e-3
IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
MAD_TO_SIGMA = 1.4826  # σ / MAD of a normal distribution
DEFAULT_WORK_SIZE = 640
FRUIT_PIXELS = ("masks", "boxes")


@dataclass
class ImageMeasures:
    """One image's numbers (see the module docstring); ``fruit_from``: "masks" or "box centres"."""

    fruit: int
    box_rel: np.ndarray
    fruit_hsv: np.ndarray
    nonfruit: tuple[np.ndarray, np.ndarray, np.ndarray]
    grey: np.ndarray
    sky: float
    sharpness: float
    noise: float
    fruit_from: str
    size: tuple[int, int]
    work_size: tuple[int, int]


def unwrap_hue(h: np.ndarray) -> np.ndarray:
    """OpenCV hue (0–179) -> −30 … 149 (hues ≥ :data:`HUE_CUT` minus 180)."""
    h = np.asarray(h, np.int16)
    return np.where(h >= HUE_CUT, h - 180, h)


def sky_mask(hsv: np.ndarray) -> np.ndarray:
    """Sky-coloured pixels of an HSV image (the rule of the module docstring), whole image."""
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    return (v >= SKY_MIN_V) & ((s <= SKY_MAX_S) | ((h >= SKY_HUE[0]) & (h <= SKY_HUE[1])))


def sky_fraction(hsv: np.ndarray) -> float:
    """Share of the upper half (rows ``y < H // 2``) that is sky-coloured; 0 for an image one row high."""
    top = hsv[: hsv.shape[0] // 2]
    return float(sky_mask(top).mean()) if top.size else 0.0


def sharpness(grey: np.ndarray) -> float:
    """log10 of the variance of the Laplacian (grey levels², floored at :data:`SHARPNESS_FLOOR`)."""
    g = grey if grey.dtype == np.uint8 else np.asarray(grey, np.float64)
    lap = cv2.Laplacian(g, cv2.CV_64F, ksize=1)
    return float(np.log10(max(lap.var(), SHARPNESS_FLOOR)))


def noise_sigma(grey: np.ndarray) -> float:
    """Noise σ in grey levels: 1.4826 · MAD of Immerkær's high-pass / 6 (valid pixels, no border)."""
    r = cv2.filter2D(np.asarray(grey, np.float32), -1, IMMERKAER, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    if r.size == 0:
        return 0.0
    return float(MAD_TO_SIGMA * np.median(np.abs(r - np.median(r))) / 6.0)


def _span(a: float, b: float, n: int) -> slice:
    """Pixels ``i`` whose centre ``i + 0.5`` lies in the edge interval [a, b); at least the one under the
    middle; clipped to 0 … n − 1."""
    i0, i1 = int(np.ceil(a - 0.5)), int(np.ceil(b - 0.5))
    if i1 <= i0:
        i0 = int(np.floor((a + b) / 2))
        i1 = i0 + 1
    i0 = min(max(i0, 0), n - 1)
    return slice(i0, min(max(i1, i0 + 1), n))


def box_pixels(box, W: int, H: int, shrink: float = 0.0) -> tuple[slice, slice]:
    """(rows, cols) of the pixels whose centres lie in the pixel-edge box ``[x1, y1, x2, y2]`` after removing
    ``shrink`` of its width and height (half on each side); at least one pixel."""
    x1, y1, x2, y2 = (float(v) for v in box)
    dx, dy = (x2 - x1) * shrink / 2, (y2 - y1) * shrink / 2
    return _span(y1 + dy, y2 - dy, H), _span(x1 + dx, x2 - dx, W)


def _scale(bgr, boxes, masks, work_size: int):
    H, W = bgr.shape[:2]
    f = work_size / max(W, H) if work_size and max(W, H) > work_size else 1.0
    if f == 1.0:
        return bgr, boxes, masks
    w, h = max(1, round(W * f)), max(1, round(H * f))
    bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
    boxes = boxes * [w / W, h / H, w / W, h / H]
    if masks is not None:
        masks = [cv2.resize(m.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0 for m in masks]
    return bgr, boxes, masks


def measure_image(bgr: np.ndarray, boxes: np.ndarray, masks, fruit_pixels: str = "masks",
                  work_size: int = DEFAULT_WORK_SIZE) -> ImageMeasures:
    """The numbers of one 8-bit BGR image with its fruit ``boxes`` (N, 4) pixel-edge ``[x1, y1, x2, y2]`` and
    ``masks`` (N bool images, or None); ``fruit_pixels`` "masks" (masks where given) or "boxes" (box-centre
    patches and outside-the-boxes on every image)."""
    H0, W0 = bgr.shape[:2]
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    rel = np.sqrt((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1]) / (W0 * H0))
    if fruit_pixels == "boxes":
        masks = None
    bgr, boxes, masks = _scale(bgr, boxes, masks, work_size)
    H, W = bgr.shape[:2]
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    hu = unwrap_hue(hsv[..., 0])
    fruit = np.zeros((H, W), bool)
    hsv_med = np.zeros((len(boxes), 3))
    for k, b in enumerate(boxes):
        m = None if masks is None else masks[k]
        if m is not None and m.any():
            h, sv = hu[m], hsv[m]
            fruit |= m
        else:
            patch = box_pixels(b, W, H, shrink=0.5)
            h, sv = hu[patch].ravel(), hsv[patch].reshape(-1, 3)
            if masks is None:
                fruit[box_pixels(b, W, H)] = True
        hsv_med[k] = np.median(h), np.median(sv[:, 1]), np.median(sv[:, 2])
    bg = ~fruit
    nonfruit = (np.bincount((hu[bg] - HUE_BINS[0]).ravel(), minlength=len(HUE_BINS)),
                np.bincount(hsv[..., 1][bg].ravel(), minlength=256), np.bincount(hsv[..., 2][bg].ravel(), minlength=256))
    return ImageMeasures(
        fruit=len(boxes), box_rel=rel, fruit_hsv=hsv_med, nonfruit=nonfruit,
        grey=np.bincount(grey.ravel(), minlength=256), sky=sky_fraction(hsv), sharpness=sharpness(grey),
        noise=noise_sigma(grey), fruit_from="masks" if masks is not None else "box centres",
        size=(W0, H0), work_size=(W, H))
