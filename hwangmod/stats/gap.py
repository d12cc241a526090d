"""``hwangmod stats DATASET --against REAL``: how a synthetic dataset differs from real photos.

Each side's images (:mod:`hwangmod.stats.sources`) are measured one by one (:mod:`hwangmod.stats.measure`)
into per-image, per-fruit and per-pixel distributions (:data:`STATISTICS`); each statistic gets both sides'
quantiles (p10, p50, p90), mean and standard deviation, the shift of the median (synthetic − real) and the
1-D Wasserstein distance ``W1`` (``scipy.stats.wasserstein_distance``: the mean distance the values must move
to turn one distribution into the other, in the statistic's own unit), also divided by the real side's
standard deviation. Pixel statistics are pooled 1-unit histograms (exact for 8-bit values), so memory does
not grow with the images; per-image and per-fruit values are kept as lists. ``max_images`` bounds the cost:
that many images per side, evenly spaced over the side's list (all when 0).
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np

from hwangmod.bop import images
from hwangmod.core.errors import FormatError, HwangmodError
from hwangmod.stats import measure as ms
from hwangmod.stats.sources import LabelledImage, dataset_images, real_images

# key: (title, unit, one value per ...)
STATISTICS = {
    "fruit_per_image": ("visible fruit per image", "fruit", "image"),
    "box_size": ("box size, sqrt(box area / image area)", "share of the image side", "fruit"),
    "fruit_hue": ("fruit hue (median per fruit)", "OpenCV H (−30…149)", "fruit"),
    "fruit_saturation": ("fruit saturation (median per fruit)", "OpenCV S (0–255)", "fruit"),
    "fruit_value": ("fruit value (median per fruit)", "OpenCV V (0–255)", "fruit"),
    "nonfruit_hue": ("non-fruit hue", "OpenCV H (−30…149)", "pixel"),
    "nonfruit_saturation": ("non-fruit saturation", "OpenCV S (0–255)", "pixel"),
    "nonfruit_value": ("non-fruit value", "OpenCV V (0–255)", "pixel"),
    "brightness": ("brightness (grey level)", "grey level (0–255)", "pixel"),
    "sky_fraction": ("sky fraction of the upper half", "share (0–1)", "image"),
    "sharpness": ("sharpness, log10 var(Laplacian)", "log10 grey level²", "image"),
    "noise": ("noise σ (MAD of a high-pass)", "grey level", "image"),
}
DEFAULT_MAX_IMAGES = 1000
PLOT_BINS = 40
SKY_RULE = (f"upper half of the image (rows y < H/2); a pixel is sky when V >= {ms.SKY_MIN_V} and (S <= {ms.SKY_MAX_S} "
            f"or {ms.SKY_HUE[0]} <= H <= {ms.SKY_HUE[1]}), OpenCV HSV")


class Side:
    """One side's distributions: lists per image and per fruit, pooled histograms per pixel."""

    def __init__(self, name: str, path, labels: str):
        self.name, self.path, self.labels = name, str(path), labels
        self.values: dict[str, list] = {k: [] for k, v in STATISTICS.items() if v[2] != "pixel"}
        self.hists = {"nonfruit_hue": np.zeros(len(ms.HUE_BINS), np.int64), "nonfruit_saturation": np.zeros(256, np.int64),
                      "nonfruit_value": np.zeros(256, np.int64), "brightness": np.zeros(256, np.int64)}
        self.images = self.images_total = self.fruit = 0
        self.fruit_from: Counter = Counter()
        self.sizes: Counter = Counter()
        self.work_sizes: Counter = Counter()

    def add(self, m: ms.ImageMeasures) -> None:
        self.images += 1
        self.fruit += m.fruit
        self.fruit_from[m.fruit_from] += m.fruit
        self.sizes[f"{m.size[0]}x{m.size[1]}"] += 1
        self.work_sizes[f"{m.work_size[0]}x{m.work_size[1]}"] += 1
        v = self.values
        v["fruit_per_image"].append(m.fruit)
        v["box_size"].extend(m.box_rel.tolist())
        for k, col in (("fruit_hue", 0), ("fruit_saturation", 1), ("fruit_value", 2)):
            v[k].extend(m.fruit_hsv[:, col].tolist())
        v["sky_fraction"].append(m.sky)
        v["sharpness"].append(m.sharpness)
        v["noise"].append(m.noise)
        for k, h in zip(("nonfruit_hue", "nonfruit_saturation", "nonfruit_value"), m.nonfruit):
            self.hists[k] += h
        self.hists["brightness"] += m.grey

    def distribution(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(values, weights) of one statistic: histogram bins with their counts, or samples of weight 1."""
        if key in self.hists:
            vals = ms.HUE_BINS if key.endswith("hue") else np.arange(256)
            return vals.astype(float), self.hists[key].astype(float)
        v = np.asarray(self.values[key], float)
        return v, np.ones_like(v)

    def header(self) -> dict:
        return {"path": self.path, "labels": self.labels, "images": self.images, "images_total": self.images_total,
                "fruit": self.fruit, "fruit_colour_from": dict(self.fruit_from), "image_sizes": dict(self.sizes),
                "work_sizes": dict(self.work_sizes)}


def pick(items: list, max_images: int) -> list:
    """``max_images`` items evenly spaced over ``items`` (first and last included); all when 0 or fewer."""
    if not max_images or len(items) <= max_images:
        return list(items)
    return [items[i] for i in np.unique(np.linspace(0, len(items) - 1, max_images).round().astype(int))]


def measure_side(side: Side, recs: list[LabelledImage], fruit_pixels: str, work_size: int, max_images: int,
                 progress=None) -> Side:
    """Measure ``recs`` (at most ``max_images`` of them) into ``side``; ``progress(side, done, total)``."""
    import cv2

    side.images_total = len(recs)
    chosen = pick(recs, max_images)
    for i, rec in enumerate(chosen):
        bgr = images.read_image(rec.path, cv2.IMREAD_COLOR)
        H, W = bgr.shape[:2]
        boxes, masks = rec.labels(W, H)
        if masks is not None and any(m.shape != (H, W) for m in masks):
            raise FormatError(f"a mask is not the image's size {W}×{H}", rec.path)
        side.add(ms.measure_image(bgr, boxes, masks, fruit_pixels, work_size))
        if progress is not None:
            progress(side.name, i + 1, len(chosen))
    return side


def summary(values: np.ndarray, weights: np.ndarray) -> dict:
    """n, mean, std, p10, p50, p90 of a weighted sample (quantile: the first value whose cumulative weight
    reaches q of the total); None entries for an empty one."""
    keep = weights > 0
    v, w = values[keep], weights[keep]
    if not v.size:
        return {"n": 0, "mean": None, "std": None, "p10": None, "p50": None, "p90": None}
    o = np.argsort(v, kind="stable")
    v, w = v[o], w[o]
    cum = np.cumsum(w)
    q = {f"p{int(p * 100)}": float(v[min(int(np.searchsorted(cum, p * cum[-1], side="left")), len(v) - 1)])
         for p in (0.1, 0.5, 0.9)}
    mean = float(np.average(v, weights=w))
    return {"n": int(round(w.sum())), "mean": mean, "std": float(np.sqrt(np.average((v - mean) ** 2, weights=w))), **q}


def _plot_hist(key, syn, real) -> dict:
    """Common bins for the figure: the 8-bit histograms merged into 64 bars, samples into PLOT_BINS (one per
    integer for counts); densities so sides of different sizes compare."""
    (sv, sw), (rv, rw) = syn, real
    allv = np.concatenate([sv[sw > 0], rv[rw > 0]])
    if not allv.size:
        return {"edges": [], "synthetic": [], "real": []}
    lo, hi = float(allv.min()), float(allv.max())
    if key == "fruit_per_image":
        edges = np.arange(np.floor(lo) - 0.5, np.ceil(hi) + 1.5, max(1.0, np.ceil((hi - lo + 1) / PLOT_BINS)))
    elif key in ("nonfruit_hue", "nonfruit_saturation", "nonfruit_value", "brightness"):
        edges = np.linspace(lo - 0.5, hi + 0.5, min(64, int(hi - lo) + 1) + 1)
    else:
        edges = np.linspace(lo, hi if hi > lo else lo + 1e-6, PLOT_BINS + 1)
    dens = [np.histogram(v, edges, weights=w, density=bool(w.sum()))[0] if w.sum() else np.zeros(len(edges) - 1)
            for v, w in (syn, real)]
    return {"edges": edges.tolist(), "synthetic": dens[0].tolist(), "real": dens[1].tolist()}


def compare(syn: Side, real: Side) -> dict:
    """{statistic: {title, unit, per, synthetic, real (summaries), median_shift, wasserstein, w1_over_real_std,
    hist (for the figure)}}."""
    from scipy.stats import wasserstein_distance

    out = {}
    for key, (title, unit, per) in STATISTICS.items():
        a, b = syn.distribution(key), real.distribution(key)
        sa, sb = summary(*a), summary(*b)
        w1 = float(wasserstein_distance(a[0], b[0], a[1], b[1])) if sa["n"] and sb["n"] else None
        out[key] = {"title": title, "unit": unit, "per": per, "synthetic": sa, "real": sb,
                    "median_shift": None if w1 is None else sa["p50"] - sb["p50"], "wasserstein": w1,
                    "w1_over_real_std": None if w1 is None or not sb["std"] else w1 / sb["std"],
                    "hist": _plot_hist(key, a, b)}
    return out


def _notes(syn: Side, real: Side, fruit_pixels: str, max_images: int) -> list[str]:
    notes = []
    for s in (syn, real):
        if s.images < s.images_total:
            notes.append(f"{s.name}: {s.images} of {s.images_total} images measured, evenly spaced "
                         f"(--max-images {max_images}; 0 = all)")
        if s.fruit == 0:
            notes.append(f"{s.name}: no fruit, so the fruit statistics have no distance")
    if set(syn.fruit_from) != set(real.fruit_from) and syn.fruit and real.fruit:
        notes.append(f"fruit colour: synthetic from {' and '.join(sorted(syn.fruit_from))}, real from "
                     f"{' and '.join(sorted(real.fruit_from))}; --fruit-pixels boxes samples both sides alike")

    def long_side(s: Side) -> float:
        sides = [max(int(x) for x in k.split("x")) for k, n in s.work_sizes.items() for _ in range(n)]
        return float(np.median(sides)) if sides else 0.0

    a, b = long_side(syn), long_side(real)
    if a and b and abs(a - b) > 0.1 * max(a, b):
        notes.append(f"sharpness and noise compare pixels of different scale (long side: synthetic {a:.0f} px, real "
                     f"{b:.0f} px); --work-size {int(min(a, b))} brings both sides to one scale")
    return notes


def domain_gap(dataset, real, splits=None, fruit_pixels: str = "masks", work_size: int = ms.DEFAULT_WORK_SIZE,
               max_images: int = DEFAULT_MAX_IMAGES, progress=None) -> dict:
    """The report (JSON-ready) of ``dataset`` (BOP, ``splits``) against the real-photo folder ``real``."""
    if fruit_pixels not in ms.FRUIT_PIXELS:
        raise HwangmodError(f"--fruit-pixels must be one of {', '.join(ms.FRUIT_PIXELS)}, got {fruit_pixels!r}")
    if work_size < 0 or max_images < 0:
        raise HwangmodError(f"--work-size and --max-images must be 0 or more, got {work_size} and {max_images}")
    real_recs, kind = real_images(real)  # the real folder first: its mistakes are the likely ones
    syn_recs = dataset_images(dataset, splits)
    t0 = time.process_time()
    rl = measure_side(Side("real", real, kind), real_recs, fruit_pixels, work_size, max_images, progress)
    syn = measure_side(Side("synthetic", dataset, "BOP"), syn_recs, fruit_pixels, work_size, max_images, progress)
    cpu = time.process_time() - t0
    return {"synthetic": syn.header(), "real": rl.header(),
            "settings": {"fruit_pixels": fruit_pixels, "work_size": work_size, "max_images": max_images,
                         "hue_cut": ms.HUE_CUT, "sky_rule": SKY_RULE, "box_centre_patch": "middle half of the box"},
            "statistics": compare(syn, rl), "notes": _notes(syn, rl, fruit_pixels, max_images),
            "cpu_s_per_image": cpu / max(1, syn.images + rl.images)}


def _q(s: dict, fmt: str) -> str:
    if s["p50"] is None:
        return "-"
    return f"{s['p50']:{fmt}} [{s['p10']:{fmt}}…{s['p90']:{fmt}}]"


FORMATS = {"fruit_per_image": ".0f", "box_size": ".3f", "sky_fraction": ".2f", "sharpness": ".2f", "noise": ".2f"}


def format_gap_table(report: dict) -> str:
    """The printed table: per statistic both sides' p50 [p10…p90], W1 and W1 / σ(real), then the notes."""
    s, r = report["synthetic"], report["real"]
    head = (f"domain gap: {s['path']} ({s['images']} images, {s['fruit']} fruit) against {r['path']} "
            f"({r['images']} images, {r['fruit']} fruit, {r['labels']} labels)")
    cols = ["statistic", "per", "synthetic p50 [p10…p90]", "real p50 [p10…p90]", "W1", "W1/σ real"]
    rows = []
    for key, st in report["statistics"].items():
        f = FORMATS.get(key, ".0f")
        w, z = st["wasserstein"], st["w1_over_real_std"]
        rows.append([key, st["per"], _q(st["synthetic"], f), _q(st["real"], f), "-" if w is None else f"{w:.3g}",
                     "-" if z is None else f"{z:.2f}"])
    wd = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
    lines = [head, "  ".join(c.ljust(wd[i]) for i, c in enumerate(cols))]
    lines += ["  ".join(v.ljust(wd[i]) for i, v in enumerate(row)) for row in rows]
    lines.append("W1: 1-D Wasserstein distance in the statistic's unit (0 = same distribution); W1/σ real: the same "
                 "in standard deviations of the real side (docs/stats.md)")
    lines += [f"note: {n}" for n in report["notes"]]
    return "\n".join(lines)


def write_report(report: dict, out_dir) -> list[Path]:
    """``OUT/domain_gap.json`` and ``OUT/domain_gap.png``; returns both paths."""
    import json

    from hwangmod.core.atomic import write_text_atomic
    from hwangmod.stats.gap_plots import plot_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js = out / "domain_gap.json"
    write_text_atomic(js, json.dumps(report, indent=1) + "\n")
    return [js, plot_report(report, out / "domain_gap.png")]
