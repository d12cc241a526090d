"""Benchmark: `hwangmod export` images/s per target on a 1,000-image dataset.

The dataset: ``--distinct`` 640x480 images (``--distinct / 2`` scenes x 2 views, 10 fruit and 20 leaves per
scene, volume preset: bench/validate.py's dataset) rendered with the raster engine (exact labels, flat-shaded RGB: an exporter's work does
not depend on the shading), then replicated by hard-linking whole scene folders under new scene ids until
the split holds ``--images`` images. Replicas share inodes, so the page cache is warm for all of them after
the first read: the figures are warm-cache rates. Each configuration runs ``--repeats`` times in this
process (imports excluded) into a fresh output folder on the same file system as the dataset (so ``--link``
makes hard links); images/s = images / wall seconds, and ``cpu_median`` = images / CPU seconds of this
process (what a machine shared with other jobs still gives a fair idea of).

Prints runs / min / median / max of images/s and writes bench/results/export.json.
Run: .venv/bin/python bench/export.py [--images 1000] [--distinct 100] [--repeats 3] [--keep DIR]
"""

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from validate import build as render_distinct  # noqa: E402

from _common import report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SPLIT = "train_pbr"

CONFIGS = [  # (label, target, kwargs)
    ("yolo detect --link", "yolo", {"task": "detect", "link": True}),
    ("yolo segment --link", "yolo", {"task": "segment", "link": True}),
    ("coco (polygons) --link", "coco", {"link": True}),
    ("coco --seg rle --link", "coco", {"seg": "rle", "link": True}),
    ("yolo detect (copy)", "yolo", {"task": "detect"}),
    ("coco (polygons, copy)", "coco", {}),
    ("linemod", "linemod", {}),
    ("webdataset", "webdataset", {}),
]


def build(d: Path, images: int, distinct: int) -> Path:
    """Render ``distinct`` images into ``d/src`` and replicate its scenes into ``d/ds`` up to ``images``."""
    out = d / "ds"
    if (out / SPLIT).is_dir() and len(list((out / SPLIT).iterdir())) >= images // 2:
        return out
    (d / "distinct").mkdir(exist_ok=True)
    src = render_distinct(d / "distinct", distinct)  # bench/validate.py's dataset: same preset, seed, size
    from hwangmod.bop.layout import DatasetLayout

    sdl = DatasetLayout(src)
    scenes = sdl.scene_ids(SPLIT)
    shutil.rmtree(out, ignore_errors=True)
    for p in src.iterdir():  # camera, models, classes: as they are
        if p.name != SPLIT:
            (shutil.copytree if p.is_dir() else shutil.copyfile)(p, out / p.name)
    for k in range(images // 2):
        shutil.copytree(sdl.scene(SPLIT, scenes[k % len(scenes)]).dir, out / SPLIT / f"{k:06d}", copy_function=os.link)
    return out


def run_one(target: str, root: Path, out: Path, kw: dict) -> tuple[float, float]:
    from hwangmod.export import export_coco, export_linemod, export_webdataset, export_yolo

    fn = {"yolo": export_yolo, "coco": export_coco, "linemod": export_linemod, "webdataset": export_webdataset}[target]
    shutil.rmtree(out, ignore_errors=True)
    t, c = time.perf_counter(), time.process_time()
    fn(root, out, **kw)
    return time.perf_counter() - t, time.process_time() - c


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--distinct", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", action="append", help="run only configurations whose label contains this")
    ap.add_argument("--keep", type=Path, help="render into (and reuse) this folder")
    a = ap.parse_args()
    rows, raw = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        root = build(d, a.images, a.distinct)
        from hwangmod.bop.dataset import load_scene
        from hwangmod.bop.layout import DatasetLayout

        dl = DatasetLayout(root)
        n_img = n_inst = 0
        for sid in dl.scene_ids(SPLIT)[: a.distinct // 2]:
            sc = load_scene(dl.scene(SPLIT, sid))
            n_img += len(sc.im_ids)
            n_inst += sum(i["px_count_visib"] > 0 for im in sc.im_ids for i in sc.gt_info[im])
        for label, target, kw in CONFIGS:
            if a.only and not any(s in label for s in a.only):
                continue
            runs = [run_one(target, root, d / "out", kw) for _ in range(a.repeats)]
            rates, cpu = [a.images / w for w, _ in runs], [a.images / c for _, c in runs]
            raw[label] = {"wall": rates, "cpu": cpu}
            rows.append({"exporter": label, "images": a.images, "runs": len(rates), "min": min(rates),
                         "median": statistics.median(rates), "max": max(rates), "cpu_median": statistics.median(cpu)})
        shutil.rmtree(d / "out", ignore_errors=True)
    report("export", rows, {"images": a.images, "distinct": a.distinct, "size": "640x480",
                            "visible_instances_per_image": n_inst / max(n_img, 1), "images_per_s": raw})
