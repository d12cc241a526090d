"""Benchmark: `hwangmod validate` (all checks) and `hwangmod stats` images/s, and memory against size.

A 640x480 dataset with ~10 fruit and ~20 leaves per scene is rendered once with the raster engine
(exact labels; RGB is flat-shaded, which does not change the validator's work), then its scene folders
are replicated to reach the target sizes (validation cost per image does not depend on which scene it is).
Each measurement runs in a fresh process so peak RSS is per size.
Run: .venv/bin/python bench/validate.py [--images 1000] [--base-scenes 10]
"""

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SPLIT = "train_pbr"  # the job's default split

MEASURE = r"""
import json, resource, sys, time
from hwangmod.validate import validate_dataset
from hwangmod.stats import dataset_stats
root, what, workers = sys.argv[1], sys.argv[2], int(sys.argv[3])
t = time.perf_counter()
if what == "validate":
    r = validate_dataset(root, workers=workers)
    n, bad = r.images_checked, r.errors
else:
    s = dataset_stats(root)
    n, bad = sum(v["images"] for v in s.values()), 0
dt = time.perf_counter() - t
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps({"images": n, "seconds": dt, "errors": bad, "rss_mb": rss, "child_rss_mb": kids}))
"""


def build(d: Path, base_scenes: int, images: int) -> Path:
    preset = (REPO / "scenes" / "volume.toml").read_text()
    preset = preset.replace("count = [6, 12]", "count = 10").replace("count = [12, 24]", "count = 20")
    (d / "bench.toml").write_text(preset)
    (d / "job.toml").write_text(f"""
[job]
scenes = {base_scenes}
views = 2
seed = 11
scene = "{d / 'bench.toml'}"
output = "{d / 'base'}"
models = "{REPO / 'meshes/models'}"
occluders = "{REPO / 'meshes/occluders'}"
[render]
engine = "raster"
width = 640
height = 480
""")
    from hwangmod.farm.runner import render_job

    render_job(d / "job.toml", progress=False)
    return replicate(d / "base", d / f"ds{images}", images)


def replicate(src_root: Path, out: Path, images: int) -> Path:
    """A copy of ``src_root`` whose split holds ``images // 2`` scenes (2 views each), cycling its scenes."""
    from hwangmod.bop.layout import DatasetLayout

    src, dst = DatasetLayout(src_root), DatasetLayout(out)
    shutil.copytree(src_root, out, ignore=shutil.ignore_patterns(SPLIT))
    dst.split_dir(SPLIT).mkdir()
    scenes = src.scene_ids(SPLIT)
    for k in range(images // 2):
        shutil.copytree(src.scene(SPLIT, scenes[k % len(scenes)]).dir, dst.scene(SPLIT, k).dir)
    return out


def run(root: Path, what: str, workers: int = 1) -> dict:
    r = subprocess.run([sys.executable, "-c", MEASURE, str(root), what, str(workers)], check=True,
                       capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--base-scenes", type=int, default=10)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        from hwangmod.bop.layout import DatasetLayout

        small = build(d, a.base_scenes, a.images // 4)
        big = replicate(small, d / f"ds{a.images}", a.images)
        per = json.loads(DatasetLayout(d / "base").valid_poses_summary(SPLIT).read_text())
        inst = (per["1"]["instances"] + per["2"]["instances"]) / (2 * a.base_scenes)
        for root, label in ((small, f"{a.images // 4} images"), (big, f"{a.images} images")):
            for what, workers in (("validate", 1), ("validate", 2), ("stats", 1)):
                m = run(root, what, workers)
                assert m["errors"] == 0, m
                rows.append({"command": f"{what} --workers {workers}" if what == "validate" else what,
                             "dataset": f"{label}, 640x480, {inst:.1f} inst/img", "images_per_s": m["images"] / m["seconds"],
                             "seconds": m["seconds"], "peak_rss_mb": max(m["rss_mb"], m["child_rss_mb"])})
    report("validate", rows)
