"""Benchmark: `hwangmod stats DATASET --against REAL`, CPU seconds per image measured.

A raster-engine orchard dataset of ``--images`` 640x480 images (``--images / 2`` scenes x 2 views; exact
labels, flat-shaded RGB, camera effects) is exported with `hwangmod export coco` twice — RLE masks, and
boxes only (the segmentation removed) — and a copy of the images upscaled to 1280x960 stands for a
camera's full-size photos (measured at the default --work-size 640, so the scaling is part of the cost).
Each side is measured ``--repeats`` times in this process (`gap.measure_side`: decode, labels, measures);
the rows give CPU seconds per image (``time.process_time``, so other load on the machine does not count),
min / median / max over the runs. The fixed cost (imports of scipy and matplotlib, the W1 distances and
the figure) is one more row, per report.

Run: .venv/bin/python bench/stats.py [--images 20] [--repeats 3] [--keep DIR]
(``--keep DIR`` renders into DIR once and reuses it.)
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report, spread  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SPLIT = "train_pbr"


def build(d: Path, images: int) -> Path:
    out = d / "ds"
    if (out / SPLIT).is_dir() and len(list((out / SPLIT).iterdir())) >= images // 2:
        return out
    from hwangmod.farm.job import job_toml
    from hwangmod.farm.runner import render_job

    (d / "job.toml").write_text(job_toml(
        job={"scenes": images // 2, "views": 2, "seed": 5, "scene": REPO / "scenes/orchard.toml", "output": out,
             "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders"},
        render={"engine": "raster", "width": 640, "height": 480}))

    render_job(d / "job.toml", progress=False)
    return out


def real_copies(d: Path, ds: Path) -> dict[str, Path]:
    """{name: folder}: COCO with RLE masks, COCO boxes only, boxes only at 1280x960."""
    import cv2

    rle, boxes, big = d / "coco_rle", d / "coco_boxes", d / "coco_boxes_1280"
    if not rle.is_dir():
        subprocess.run([sys.executable, "-m", "hwangmod.cli", "export", "coco", str(ds), str(rle), "--seg", "rle"],
                       check=True, capture_output=True, cwd=REPO)
    for dst in (boxes, big):
        if dst.is_dir():
            continue
        shutil.copytree(rle, dst)
        js = dst / "annotations" / f"instances_{SPLIT}.json"
        doc = json.loads(js.read_text())
        f = 2 if dst == big else 1
        for a in doc["annotations"]:
            a.pop("segmentation", None)
            a["bbox"] = [v * f for v in a["bbox"]]
        if f != 1:
            for im in doc["images"]:
                p = dst / SPLIT / im["file_name"]
                cv2.imwrite(str(p), cv2.resize(cv2.imread(str(p)), None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC),
                            [cv2.IMWRITE_JPEG_QUALITY, 95])
                im["width"], im["height"] = im["width"] * f, im["height"] * f
        js.write_text(json.dumps(doc))
    return {"real COCO, RLE masks, 640x480": rle, "real COCO, boxes only, 640x480": boxes,
            "real COCO, boxes only, 1280x960 (scaled to 640)": big}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="render into (and reuse) this folder")
    a = ap.parse_args()
    from hwangmod.stats import gap
    from hwangmod.stats.sources import dataset_images, real_images

    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        ds = build(d, a.images)
        sides = {"synthetic BOP, visible masks, 640x480": (ds, lambda p: (dataset_images(p), "BOP"))}
        sides.update({k: (p, real_images) for k, p in real_copies(d, ds).items()})
        rows, raw, fruit = [], {}, {}
        for name, (path, reader) in sides.items():
            recs, kind = reader(path)
            runs = []
            for _ in range(a.repeats):
                t = time.process_time()
                s = gap.measure_side(gap.Side(name, path, kind), recs, "masks", 640, 0)
                runs.append((time.process_time() - t) / len(recs))
            raw[name], fruit[name] = runs, s.fruit / s.images
            sp = spread(runs)
            rows.append({"what": f"{name}, per image", "images": len(recs), "fruit/img": fruit[name],
                         **{f"cpu_ms_{k}": sp[k] * 1e3 for k in ("min", "median", "max")}, "runs": len(runs)})
        fixed = []
        for _ in range(a.repeats):  # a fresh process each time: the imports are part of the fixed cost
            code = ("import sys, time; t = time.process_time(); from hwangmod.stats import gap; "
                    "r = gap.domain_gap(sys.argv[1], sys.argv[2], max_images=1); gap.write_report(r, sys.argv[3]); "
                    "print(time.process_time() - t)")
            out = subprocess.run([sys.executable, "-c", code, str(ds), str(sides["real COCO, RLE masks, 640x480"][0]),
                                  str(d / "report")], check=True, capture_output=True, text=True, cwd=REPO)
            fixed.append(float(out.stdout.strip().splitlines()[-1]))
        sp = spread(fixed)
        rows.append({"what": "fixed, per report (imports, W1, figure; 1 image a side)", "images": 2, "fruit/img": "",
                     **{f"cpu_ms_{k}": sp[k] * 1e3 for k in ("min", "median", "max")}, "runs": len(fixed)})
    report("stats_gap", rows, {"repeats": a.repeats, "images": a.images, "cpu_s_per_image_runs": raw,
                               "fixed_cpu_s_runs": fixed, "clock": "time.process_time (CPU seconds)"})
