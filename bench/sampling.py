"""Benchmark: scene sampling (``sample_scene``) per preset, the stage that hwangmod/core/exact.py's
machine-independent arithmetic runs in. 640x480 job (the default camera), scenes 0..--scenes-1 per run,
one warm-up scene untimed; every figure is CPU seconds (``time.process_time``: this process, all threads)
per scene, min / median / max over ``--runs`` runs.
Run: .venv/bin/python bench/sampling.py [--runs 3] [--scenes 4]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import report, spread  # noqa: E402
from conftest import write_job  # noqa: E402
from hwangmod.farm.job import load_job  # noqa: E402
from hwangmod.scene.assets import load_assets  # noqa: E402
from hwangmod.scene.sampler import sample_scene  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed runs per preset")
    ap.add_argument("--scenes", type=int, default=4, help="scenes per run")
    a = ap.parse_args(argv)
    d = Path(tempfile.mkdtemp())
    rows = []
    for preset in ("volume", "canopy", "single", "orchard"):
        job = load_job(write_job(d, name=preset, scene=preset, width=640, height=480))
        assets = load_assets(job.job["models"], job.job["occluders"], [1, 2])
        sample_scene(job.preset, job.sampling(), assets, 0)
        runs = []
        for _ in range(a.runs):
            t = time.process_time()
            for k in range(a.scenes):
                sample_scene(job.preset, job.sampling(), assets, k)
            runs.append((time.process_time() - t) / a.scenes)
        s = spread(runs)
        rows.append({"preset": preset, "runs": s["runs"], "cpu s/scene min": s["min"], "median": s["median"], "max": s["max"]})
    report("sampling", rows, {"scenes_per_run": a.scenes, "clock": "process_time (CPU seconds)"})


if __name__ == "__main__":
    main()
