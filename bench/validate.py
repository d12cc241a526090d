"""Benchmark: `hwangmod validate` (all default checks) and `hwangmod stats` images/s, cold and warm cache.

A dataset of ``--images`` DISTINCT 640x480 images (``--images / 2`` scenes x 2 views, 10 fruit and 20
leaves per scene, volume preset) is rendered with the raster engine (exact labels; flat-shaded RGB, which
does not change the validator's work). Every measurement runs in a fresh process, ``--repeats`` times:

* cold: the page cache is dropped first (``sync; echo 3 > /proc/sys/vm/drop_caches``, needs root; the
  table says "not permitted" where it is refused and the run is then skipped);
* warm: the run before (the last cold one) has read the dataset into the cache.

Prints runs / min / median / max of images/s per configuration — wall clock (``images / seconds`` inside
the call) and CPU (``images / CPU seconds`` of the process and its workers, user + system: less sensitive
to other jobs on a shared machine) — with the load average before the runs, and writes
bench/results/validate.json.
Run: .venv/bin/python bench/validate.py [--images 1000] [--repeats 3] [--keep DIR]
(``--keep DIR`` renders into DIR once and reuses it on later calls.)
"""

import argparse
import json
import os
import statistics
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
def cpu():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
c0, t = cpu(), time.perf_counter()
if what == "validate":
    r = validate_dataset(root, workers=workers)
    n, bad = r.images_checked, [str(f) for f in r.findings[:5]]
else:
    s = dataset_stats(root)
    n, bad = sum(v["images"] for v in s.values()), []
dt, dc = time.perf_counter() - t, cpu() - c0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps({"images": n, "seconds": dt, "cpu_seconds": dc, "findings": bad, "rss_mb": rss,
                  "child_rss_mb": kids}))
"""


def build(d: Path, images: int) -> Path:
    """Render ``images`` distinct images (images // 2 scenes, 2 views) into ``d / 'ds'``; reuse if done."""
    out = d / "ds"
    if (out / SPLIT).is_dir() and len(list((out / SPLIT).iterdir())) >= images // 2:
        return out
    preset = (REPO / "scenes" / "volume.toml").read_text()
    preset = preset.replace("count = [6, 12]", "count = 10").replace("count = [12, 24]", "count = 20")
    (d / "bench.toml").write_text(preset)
    from hwangmod.farm.job import job_toml
    from hwangmod.farm.runner import render_job

    (d / "job.toml").write_text(job_toml(
        job={"scenes": images // 2, "views": 2, "seed": 11, "scene": d / "bench.toml", "output": out,
             "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders"},
        render={"engine": "raster", "width": 640, "height": 480}))

    render_job(d / "job.toml", progress=False)
    return out


def drop_caches() -> bool:
    """Drop the page cache (root only); False where it is not permitted."""
    try:
        subprocess.run(["sync"], check=True)
        Path("/proc/sys/vm/drop_caches").write_text("3\n")
        return True
    except OSError:
        return False


def run(root: Path, what: str, workers: int = 1) -> dict:
    r = subprocess.run([sys.executable, "-c", MEASURE, str(root), what, str(workers)], check=True,
                       capture_output=True, text=True, cwd=REPO)
    return json.loads(r.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="render into (and reuse) this folder")
    ap.add_argument("--only", choices=("validate", "stats"), help="run only this command's configurations")
    ap.add_argument("--warm-only", action="store_true", help="skip the cold-cache runs (no drop_caches)")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        root = build(d, a.images)
        per = json.loads((root / SPLIT / "valid_poses_summary.json").read_text())
        inst = (per["1"]["instances"] + per["2"]["instances"]) / a.images
        can_drop = not a.warm_only and drop_caches()
        for what, workers in [("validate", 1), ("validate", 2), ("stats", 1)]:
            if a.only and what != a.only:
                continue
            # cold runs first (the cache dropped before each), then warm ones (the run before has read
            # every file; without root the first warm run is preceded by an unmeasured one)
            if not can_drop:
                run(root, what, workers)
            for cache in ("cold", "warm") if can_drop else ("warm",):
                rates, cpu_rates, rss, load = [], [], 0.0, os.getloadavg()[0]
                for _ in range(a.repeats):
                    if cache == "cold":
                        drop_caches()
                    m = run(root, what, workers)
                    assert not m["findings"], m
                    rates.append(m["images"] / m["seconds"])
                    cpu_rates.append(m["images"] / m["cpu_seconds"])
                    rss = max(rss, m["rss_mb"], m["child_rss_mb"])
                rows.append({"command": f"{what} --workers {workers}" if what == "validate" else what,
                             "cache": cache, "dataset": f"{a.images} distinct images, 640x480, {inst:.1f} inst/img",
                             "runs": len(rates), "min": min(rates), "median": statistics.median(rates),
                             "max": max(rates), "cpu_min": min(cpu_rates), "cpu_median": statistics.median(cpu_rates),
                             "cpu_max": max(cpu_rates), "load_avg": load, "peak_rss_mb": rss})
        if not can_drop and not a.warm_only:
            print("cold cache: not permitted (echo 3 > /proc/sys/vm/drop_caches refused)")
    report("validate", rows)
