"""Benchmark: ``hwangmod e2e`` from nothing (render, train, predict, evaluate) within a time budget.

Runs :func:`hwangmod.e2e.run_e2e` with the bundled EfficientPose (``--budget-min`` minutes, default 15, as
the issue's target is stated), prints the report's headline keys as a table and writes the whole report
to bench/results/e2e.json. Needs hwangmod[train] (and [render] for Cycles; the raster engine otherwise).
Run: .venv/bin/python bench/e2e.py [--preset orchard|volume] [--budget-min 15 | --steps N] [--input rgbd|rgb]
     [--out out/bench-e2e] [--threads 2] [--engine raster --scenes 3] [--real-test DIR]

``--cross-domain`` instead trains one model per training preset (orchard, volume) for the same number of
steps and tests each on the orchard, volume, single and canopy presets (:func:`hwangmod.e2e.run_cross_domain`):
a table of ADD-S@10 %, detection recall and found-and-right ripeness, written to bench/results/e2e_cross.json.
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

KEYS = ("preset", "input", "device", "engine", "image_size", "steps", "stem_stage", "ADD-S@10%", "ADD-S@10%_instances", "ADD-S@10%_ci95",
        "stem_axis_err_deg", "t_err_mm", "ADD-S@10%_multi", "stem_axis_err_deg_multi", "ripeness_accuracy",
        "ripeness_accuracy_all", "ripeness_accuracy_all_fruit", "detection_recall", "detection_recall_gt_fruit",
        "detection_precision", "fps", "cpu_s", "load_average", "total_s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget-min", type=float, default=15.0)
    ap.add_argument("--out", default="out/bench-e2e")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--engine", choices=("cycles", "raster"), default=None, help="default: cycles when bpy imports")
    ap.add_argument("--scenes", type=int, default=None, help="training scenes per preset (default: from the budget)")
    ap.add_argument("--input", choices=("rgb", "rgbd"), default=None, help="default rgbd (rgb with --real-test)")
    ap.add_argument("--preset", choices=("orchard", "volume"), default="orchard", help="the multi-fruit scenes")
    ap.add_argument("--phi", type=int, default=1)
    ap.add_argument("--real-test", default=None, help="real photos with COCO boxes (see docs/trainer.md)")
    ap.add_argument("--seed", type=int, default=0, help="the e2e seed (training and test scenes follow from it)")
    ap.add_argument("--cross-domain", action="store_true", help="the train-preset x test-preset table instead")
    ap.add_argument("--steps", type=int, default=None,
                    help="training steps (default: the time budget; --cross-domain: 1500 per model)")
    ap.add_argument("--test-scenes", type=int, default=40, help="--cross-domain: scenes per test preset")
    ap.add_argument("--render-size", default=None, help="WxH (default: the preset's, hwangmod.e2e.RENDER_SIZE; "
                    "--cross-domain: 160x120)")
    ap.add_argument("--keep", action="store_true", help="keep what OUT already holds (renders are resumed, not redone)")
    a = ap.parse_args()
    from hwangmod.e2e import run_cross_domain, run_e2e
    from hwangmod.pose.predict import predict_images, predict_split
    from hwangmod.pose.train import Trainer

    if a.cross_domain:
        if not a.keep:
            shutil.rmtree(a.out, ignore_errors=True)
        rep = run_cross_domain(a.out, train_scenes=a.scenes or 150, test_scenes=a.test_scenes, steps=a.steps or 1500,
                               threads=a.threads, engine=a.engine, input=a.input or "rgbd", progress=False, trainer=Trainer,
                               predict=predict_split, render_size=a.render_size)
        rep = json.loads(json.dumps(rep, default=float))
        rows = [{"train": tr, "test": te, "ADD-S@10%": c["ADD-S@10%"], "instances": c["instances"],
                 "recall": c["detection_recall"], "precision": c["detection_precision"],
                 "found+right": c["ripeness_accuracy_all"]} for tr, cols in rep["table"].items() for te, c in cols.items()]
        report("e2e_cross", rows, meta={"threads": a.threads, "report": rep})
        return

    if not a.keep:
        shutil.rmtree(a.out, ignore_errors=True)  # "from nothing": nothing rendered or trained before
    rep = run_e2e(a.out, budget_min=a.budget_min, threads=a.threads, progress=False, trainer=Trainer,
                  predict=predict_split, engine=a.engine, scenes=a.scenes, input=a.input, seed=a.seed, phi=a.phi,
                  preset=a.preset, steps=a.steps, real_test=a.real_test, predict_images=predict_images,
                  render_size=a.render_size)
    rep = json.loads(json.dumps(rep, default=float))  # numpy numbers -> JSON's
    rows = [{"key": k, "value": rep.get(k)} for k in KEYS]
    meta = {"budget_min": a.budget_min, "threads": a.threads, "engine": a.engine, "seed": a.seed, "scenes": a.scenes,
            "preset": a.preset, "steps": a.steps, "render_size": a.render_size, "kept": a.keep, "report": rep}
    report(f"e2e_{a.preset}" + ("" if rep["input"] == "rgbd" else "_rgb"), rows, meta=meta)


if __name__ == "__main__":
    main()
