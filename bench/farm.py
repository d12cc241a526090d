"""Benchmark: farm executors on this machine, and memory over a long shard.

A. The same Cycles job (default 8 scenes x 2 views, 320x240, 16 spp, volume preset) rendered inline (one
   process), and by the local executor over a grid of workers x Cycles threads (1x2, 2x1, and what
   ``--workers auto`` picks here), each a fresh ``hwangmod render`` process: images/hour, speed-up, peak
   memory per render process, and the executor's overhead per scene (local 1x2 minus inline).
B. One renderer process rendering a long shard scene after scene: resident memory after each scene.
Run: .venv/bin/python bench/farm.py [--scenes 8] [--long 80]
"""

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import report  # noqa: E402
from hwangmod.farm.job import job_toml  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    import os

    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def write_job(d: Path, scenes: int, width: int, height: int, samples: int) -> Path:
    p = d / "job.toml"
    p.write_text(job_toml(job={"scenes": scenes, "seed": 5, "scene": REPO / "scenes/volume.toml", "output": d / "out",
                               "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders"},
                          render={"width": width, "height": height, "samples": samples, "denoiser": "none",
                                  "light_bounces": 4}))
    return p


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--long", type=int, default=80)
    a = ap.parse_args()
    from hwangmod.farm.runner import render_job

    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        job = write_job(d, a.scenes, 320, 240, 16)
        import re
        import subprocess

        from hwangmod.farm.executors import plan_workers

        res = {}
        auto = plan_workers()
        grid = [("inline", None, 0), ("local 1x2", 1, 2), ("local 2x1", 2, 1), (f"local auto ({auto[0]}x{auto[1]})", "auto", None)]
        for mode, workers, threads in grid:
            shutil.rmtree(d / "out", ignore_errors=True)
            cmd = [sys.executable, "-m", "hwangmod", "render", str(job), "--no-progress"]
            if workers is not None:
                cmd += ["--executor", "local", "--workers", str(workers), "--restart-every", "1000"]
            if threads is not None:
                cmd += ["--threads", str(threads)]
            t = time.perf_counter()
            r = subprocess.run(cmd, check=True, capture_output=True, text=True)
            res[mode] = time.perf_counter() - t
            m = re.search(r"peak memory (\d+) MiB", r.stdout)
            n = 2 * a.scenes
            rows.append({"run": f"{mode}: {a.scenes} scenes x 2 views, 320x240, 16 spp", "seconds": res[mode],
                         "images_per_hour": 3600 * n / res[mode], "speedup": res["inline"] / res[mode],
                         "peak_MiB_per_process": float(m.group(1)) if m else 0.0})
        rows.append({"run": "executor overhead per scene (local 1x2 - inline)",
                     "seconds": (res["local 1x2"] - res["inline"]) / a.scenes, "images_per_hour": 0.0, "speedup": 0.0,
                     "peak_MiB_per_process": 0.0})
        long_job = write_job(d, a.long, 160, 120, 4)
        from hwangmod.farm.job import load_job
        from hwangmod.render import create_engine

        spec = load_job(long_job, out=d / "long")
        renderer = create_engine(spec.render)
        mem = []
        for k in range(a.long):
            render_job(spec, progress=False, scene_indices=[k], renderer=renderer, finalize=False)
            mem.append(rss_mb())
        for k in sorted({0, 9, a.long // 4, a.long // 2, a.long - 1}):
            rows.append({"run": f"long shard, RSS after scene {k + 1} of {a.long} (160x120, 4 spp), MB",
                         "seconds": mem[k], "images_per_hour": 0.0, "speedup": 0.0, "peak_MiB_per_process": 0.0})
    report("farm", rows)
