"""``hwangmod stats DATASET``: what is in a BOP dataset, per split and per class (JSON files only, no images).

Per class: images it is visible in (the valid-poses rule), instances, instances per image, visib_fract
histogram and occlusion bands (hidden = 0, < 0.1, 0.1-0.5, 0.5-0.9, >= 0.9), camera distance ‖cam_t_m2c‖
in mm with the share inside the harvest range (:data:`hwangmod.core.classes.HARVEST_RANGE_MM`), and amodal 2D
box sizes (bbox_obj w, h in px, visible instances). Numbers go into fixed-bin histograms, so memory does
not grow with the dataset; distance and box quantiles are exact to the bin width (5 mm, 1 px).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hwangmod.bop import jsonio, layout, valid_poses
from hwangmod.bop.dataset import dataset_classes, load_min_visib_fract
from hwangmod.core.classes import HARVEST_RANGE_MM
from hwangmod.core.errors import HwangmodError

BANDS = (("hidden", None, 0.0), ("<0.1", 0.0, 0.1), ("0.1-0.5", 0.1, 0.5), ("0.5-0.9", 0.5, 0.9), (">=0.9", 0.9, 1.01))
VISIB_BINS = np.linspace(0.0, 1.0, 21)


class Hist:
    """Fixed-edge histogram with count, mean and approximate quantiles (bin centres)."""

    def __init__(self, lo: float, hi: float, step: float):
        self.edges = np.arange(lo, hi + step, step)
        self.counts = np.zeros(len(self.edges) + 1, np.int64)  # + under/overflow
        self.n, self.sum = 0, 0.0

    def add(self, values) -> None:
        v = np.asarray(values, float)
        if v.size:
            self.counts += np.bincount(np.searchsorted(self.edges, v, side="right"), minlength=len(self.counts))
            self.n += v.size
            self.sum += float(v.sum())

    def quantile(self, q: float) -> float | None:
        if self.n == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q * self.n, side="left"))
        k = min(max(k, 1), len(self.edges) - 1)
        return float((self.edges[k - 1] + self.edges[k]) / 2)

    def share_below(self, x: float) -> float | None:
        if self.n == 0:
            return None
        return float(self.counts[: int(np.searchsorted(self.edges, x, side="right"))].sum() / self.n)


@dataclass
class ClassStats:
    images: int = 0
    instances: int = 0
    hidden: int = 0
    bands: dict = field(default_factory=lambda: {b[0]: 0 for b in BANDS})
    visib_hist: np.ndarray = field(default_factory=lambda: np.zeros(len(VISIB_BINS) - 1, np.int64))
    distance: Hist = field(default_factory=lambda: Hist(0.0, 10000.0, 5.0))
    box_w: Hist = field(default_factory=lambda: Hist(0.0, 4000.0, 1.0))
    box_h: Hist = field(default_factory=lambda: Hist(0.0, 4000.0, 1.0))
    max_per_image: int = 0

    def add_image(self, vf: np.ndarray, dist: np.ndarray, boxes: list, min_visib: float) -> None:
        n = len(vf)
        self.instances += n
        self.max_per_image = max(self.max_per_image, n)
        if n == 0:
            return
        self.images += any(valid_poses.is_visible(float(x), min_visib) for x in vf)
        self.hidden += int(np.count_nonzero(vf == 0))
        for name, lo, hi in BANDS:
            self.bands[name] += int(np.count_nonzero(vf == 0)) if lo is None else int(np.count_nonzero((vf > lo if lo == 0 else vf >= lo) & (vf < hi)))
        self.visib_hist += np.histogram(vf[vf > 0], VISIB_BINS)[0]
        self.distance.add(dist)
        vis = [b for b, x in zip(boxes, vf) if x > 0 and b[2] >= 0]
        self.box_w.add([b[2] for b in vis])
        self.box_h.add([b[3] for b in vis])

    def to_json(self, n_images: int) -> dict:
        return {
            "images": self.images,
            "instances": self.instances,
            "instances_per_image": self.instances / n_images if n_images else 0.0,
            "max_instances_per_image": self.max_per_image,
            "hidden_instances": self.hidden,
            "occlusion_bands": dict(self.bands),
            "visib_hist": {"edges": VISIB_BINS.round(2).tolist(), "counts": self.visib_hist.tolist()},
            "distance_mm": {"mean": self.distance.sum / self.distance.n if self.distance.n else None,
                            **{f"p{int(q * 100)}": self.distance.quantile(q) for q in (0.05, 0.5, 0.95)},
                            "harvest_share": self.distance.share_below(HARVEST_RANGE_MM)},
            "bbox_px": {"w_p50": self.box_w.quantile(0.5), "h_p50": self.box_h.quantile(0.5),
                        "w_p5": self.box_w.quantile(0.05), "w_p95": self.box_w.quantile(0.95)},
        }


def split_stats(root: Path, split: str, classes=None) -> tuple[dict, dict[str, ClassStats]]:
    """-> (header, {class name: ClassStats}); ``classes`` the dataset's ClassMap (default: read it)."""
    dl = layout.DatasetLayout(root)
    cm = dataset_classes(root) if classes is None else classes
    min_visib = load_min_visib_fract(dl, split)
    per_class: dict[str, ClassStats] = {}
    n_images = n_scenes = 0
    for sid in dl.scene_ids(split):
        sl = dl.scene(split, sid)
        sgt = jsonio.load_scene_gt(sl.scene_gt, check_rotation=False)
        info = jsonio.load_scene_gt_info(sl.scene_gt_info)
        n_scenes += 1
        for im_id, gts in sgt.items():
            n_images += 1
            infos = info.get(im_id)
            if infos is None or len(infos) != len(gts):
                raise HwangmodError(f"image {im_id}: {sl.scene_gt.name} and {sl.scene_gt_info.name} disagree "
                                    "(run hwangmod validate)", sl.scene_gt_info)
            obj = np.array([cm.name(g["obj_id"]) for g in gts], object)
            vf = np.array([gi["visib_fract"] for gi in infos], float)
            dist = np.array([np.linalg.norm(g["cam_t_m2c"]) for g in gts], float)
            for o in set(obj.tolist()) | set(per_class):
                sel = obj == o
                per_class.setdefault(o, ClassStats()).add_image(
                    vf[sel], dist[sel], [infos[i]["bbox_obj"] for i in np.flatnonzero(sel)], min_visib)
    return {"scenes": n_scenes, "images": n_images, "min_visib_fract": min_visib}, per_class


def dataset_stats(root, splits=None) -> dict:
    """{split: {"scenes", "images", "min_visib_fract", "classes" {name: ClassStats.to_json()}, "_raw"}} of
    ``splits`` (default: all); raises a one-line HwangmodError for a missing folder or split."""
    root = Path(root)
    splits = layout.DatasetLayout(root).select_splits(splits)
    cm = dataset_classes(root)
    out = {}
    for s in splits:
        head, per_class = split_stats(root, s, cm)
        order = {c: min(cm.obj_ids_of(c) or [10**9]) for c in per_class}
        head["classes"] = {c: dict(obj_id=order[c] if cm.obj_ids_of(c) else None, obj_ids=cm.obj_ids_of(c),
                                   **per_class[c].to_json(head["images"])) for c in sorted(per_class, key=order.get)}
        head["_raw"] = per_class
        out[s] = head
    return out


def _fmt(v, spec=".0f") -> str:
    return "-" if v is None else format(v, spec)


def format_table(stats: dict) -> str:
    cols = ["split", "class", "images", "inst", "inst/img", "hidden", "<0.1", "0.1-0.5", "0.5-0.9", ">=0.9",
            "dist p50 mm", "<=300mm", "box w×h p50"]
    rows = []
    for s, st in stats.items():
        for name, c in st["classes"].items():
            b, d, bx = c["occlusion_bands"], c["distance_mm"], c["bbox_px"]
            rows.append([s, name, f"{c['images']}/{st['images']}", str(c["instances"]), f"{c['instances_per_image']:.2f}",
                         str(b["hidden"]), str(b["<0.1"]), str(b["0.1-0.5"]), str(b["0.5-0.9"]), str(b[">=0.9"]),
                         _fmt(d["p50"]), "-" if d["harvest_share"] is None else f"{100 * d['harvest_share']:.0f}%",
                         f"{_fmt(bx['w_p50'])}×{_fmt(bx['h_p50'])}"])
    w = [max(len(c), *(len(r[i]) for r in rows)) if rows else len(c) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(cols))]
    lines += ["  ".join(v.ljust(w[i]) for i, v in enumerate(r)) for r in rows]
    return "\n".join(lines + TABLE_LEGEND)


TABLE_LEGEND = [
    "hidden, <0.1 ... >=0.9: instances by visib_fract, the visible share of the fruit (hidden: none visible)",
    f"images: those showing the class / all; dist p50: median camera distance; <={HARVEST_RANGE_MM:.0f}mm: "
    "share within harvest range",
]
MAX_BARS = 20  # a histogram plot's bars at most


def histogram_bars(hists: list[Hist], max_bars: int = MAX_BARS) -> tuple[np.ndarray, list[np.ndarray]]:
    """(left edges, [counts per histogram]): the range any of ``hists`` (same edges) occupies, merged into
    at most ``max_bars`` equal bars shared by all, so the classes' bars line up."""
    k = np.flatnonzero(sum(h.counts for h in hists)) if hists else np.zeros(0, int)
    if not k.size:
        return np.zeros(0), [np.zeros(0, np.int64) for _ in hists]
    edges_all = hists[0].edges
    lo, hi = max(k[0] - 1, 0), min(k[-1] + 1, len(edges_all) - 1)
    step = max(1, -(-(hi - lo + 1) // max_bars))
    edges = edges_all[lo:hi + 1:step]
    starts = np.arange(0, hi - lo + 1, step)
    return edges, [np.add.reduceat(h.counts[lo + 1:hi + 2], starts)[: len(edges)] for h in hists]


def write_plots(stats: dict, out_dir) -> list[Path]:
    """PNG figures per split: visibility histogram, occlusion bands, distance and box-size histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colours = {"ripe": "#e8871e", "unripe": "#5a9a2a"}
    written = []
    for s, st in stats.items():
        raw: dict[str, ClassStats] = st["_raw"]
        fig, ax = plt.subplots(2, 2, figsize=(10, 7))
        for name, c in raw.items():
            col = colours.get(name)
            centres = (VISIB_BINS[:-1] + VISIB_BINS[1:]) / 2
            ax[0, 0].step(centres, c.visib_hist, where="mid", label=f"{name} (+{c.hidden} hidden)", color=col)
            ax[0, 1].bar([f"{b}\n{name}" for b in c.bands], list(c.bands.values()), color=col, alpha=0.8)
        for a, attr, label in ((ax[1, 0], "distance", "distance to camera (mm)"), (ax[1, 1], "box_w", "bbox_obj width (px)")):
            edges, counts = histogram_bars([getattr(c, attr) for c in raw.values()])
            for name, vals in zip(raw, counts):
                if edges.size:
                    a.bar(edges, vals, width=(edges[1] - edges[0]) if len(edges) > 1 else 1.0, align="edge",
                          alpha=0.6, color=colours.get(name), label=name)
            a.set_xlabel(label)
        ax[1, 0].axvline(HARVEST_RANGE_MM, color="k", ls="--", lw=1, label="harvest range")
        ax[0, 0].set_xlabel("visib_fract")
        ax[0, 0].set_ylabel("instances")
        ax[0, 1].set_title("occlusion bands")
        ax[0, 1].tick_params(axis="x", labelsize=7)
        ax[0, 0].set_title("visibility of the instances")
        ax[1, 0].set_title("camera distance")
        ax[1, 1].set_title("box width")
        for a in ax.ravel():
            a.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: whole numbers
            a.set_ylabel("instances")
        for a in (ax[0, 0], ax[1, 0], ax[1, 1]):
            a.legend(fontsize=8)
        fig.suptitle(f"{s}: {st['images']} images in {st['scenes']} scenes")
        fig.tight_layout()
        p = out / f"{s}_stats.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
    return written
