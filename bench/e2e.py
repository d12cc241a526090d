"""Benchmark: ``hwangmod e2e`` from nothing (render, train, predict, evaluate) within a time budget.

Runs :func:`hwangmod.e2e.run_e2e` with the bundled EfficientPose (``--budget-min`` minutes, default 15, as
the issue's target is stated), prints the report's headline keys as a table and writes the whole report
to bench/results/e2e.json. Needs hwangmod[train] (and [render] for Cycles; the raster engine otherwise).
Run: .venv/bin/python bench/e2e.py [--budget-min 15] [--out out/bench-e2e] [--threads 2] [--engine raster --scenes 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import report  # noqa: E402

KEYS = ("input", "device", "engine", "ADD-S@10%", "ADD-S@10%_instances", "ADD-S@10%_ci95", "ADD-S@10%_multi",
        "ripeness_accuracy", "ripeness_accuracy_all", "detection_recall", "detection_precision", "fps", "total_s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget-min", type=float, default=15.0)
    ap.add_argument("--out", default="out/bench-e2e")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--engine", choices=("cycles", "raster"), default=None, help="default: cycles when bpy imports")
    ap.add_argument("--scenes", type=int, default=None, help="training scenes per preset (default: from the budget)")
    a = ap.parse_args()
    from hwangmod.e2e import run_e2e
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import Trainer

    shutil.rmtree(a.out, ignore_errors=True)  # "from nothing": nothing rendered or trained before
    rep = run_e2e(a.out, budget_min=a.budget_min, threads=a.threads, progress=False, trainer=Trainer,
                  predict=predict_split, engine=a.engine, scenes=a.scenes)
    rep = json.loads(json.dumps(rep, default=float))  # numpy numbers -> JSON's
    rows = [{"key": k, "value": rep.get(k)} for k in KEYS]
    report("e2e", rows, meta={"budget_min": a.budget_min, "threads": a.threads, "engine": a.engine,
                              "scenes": a.scenes, "report": rep})


if __name__ == "__main__":
    main()
