"""``hwangmod e2e``: the end-to-end proof that a model trained on hwangmod data works.

Renders a training set (single-fruit and multi-fruit scenes) and held-out test sets with other seeds,
merges the training parts, trains the bundled EfficientPose within the time budget, predicts the test
sets and evaluates: ADD-S@10 % (and the rest of the accuracy table) on single-fruit scenes, ripeness
accuracy on multi-fruit scenes, inference FPS. Prints one report and writes OUT/report.json.
Cycles renders when bpy is installed (the raster engine otherwise, and the report says so).

The harness is model-agnostic and imports farm and evaluate only: the model comes in as ``trainer``
(a class like :class:`hwangmod.pose.train.Trainer`) and ``predict`` (like
:func:`hwangmod.pose.predict.predict_split`). ``hwangmod e2e`` (:mod:`hwangmod.pose.cli`) passes the bundled
EfficientPose, so pose imports e2e and never the other way round.
"""

from __future__ import annotations

import importlib.util
import json
import time
from pathlib import Path

from hwangmod.errors import HwangmodError

REPO = Path(__file__).resolve().parents[1]


def _job(path: Path, preset: str, out: Path, scenes: int, seed: int, split: str, engine: str, w: int, h: int, spp: int):
    path.write_text(f"""
[job]
name = "{path.stem}"
split = "{split}"
scenes = {scenes}
views = 2
seed = {seed}
scene = "{REPO / 'scenes' / (preset + '.toml')}"
output = "{out}"
models = "{REPO / 'meshes' / 'models'}"
occluders = "{REPO / 'meshes' / 'occluders'}"
[render]
engine = "{engine}"
width = {w}
height = {h}
samples = {spp}
adaptive_threshold = 0.0
""")
    return path


def run_e2e(out="out/e2e", budget_min: float = 15.0, seed: int = 0, threads: int = 2, scenes: int | None = None,
            engine: str | None = None, phi: int = 1, progress: bool = True, *, trainer, predict) -> dict:
    """Render, train, predict, evaluate (see the module docstring) -> the report (also OUT/report.json).

    ``trainer(root, split, phi=, out=, seed=, threads=, progress=)`` must offer ``fit(epochs=, budget_s=)``
    -> history, ``size``, ``ds``, ``epoch`` and ``step``; ``predict(run_dir, dataset, split, csv,
    threads=)`` writes a BOP19 results CSV and returns {"fps", "detections", ...}."""
    from hwangmod.evaluate.data import load_split
    from hwangmod.evaluate.poses import evaluate_poses
    from hwangmod.evaluate.results import load_results
    from hwangmod.evaluate.ripeness import evaluate_ripeness
    from hwangmod.farm.merge import merge
    from hwangmod.farm.runner import render_job

    if budget_min <= 0:
        raise HwangmodError(f"--budget-min must be positive, got {budget_min}")
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    engine = engine or ("cycles" if importlib.util.find_spec("bpy") else "raster")
    n_train = scenes or max(20, int(10 * budget_min))  # per preset
    n_test = max(10, n_train // 5)
    W, H, spp = 160, 120, 8
    parts = {}
    for name, preset, n, s, split in (("train-single", "single", n_train, seed + 1, "train_pbr"),
                                      ("train-multi", "volume", n_train, seed + 2, "train_pbr"),
                                      ("test-single", "single", n_test, seed + 101, "test"),
                                      ("test-multi", "volume", n_test, seed + 102, "test")):
        job = _job(out / f"{name}.toml", preset, out / name, n, s, split, engine, W, H, spp)
        parts[name] = render_job(job, progress=progress)
    train_root = out / "train"
    if not train_root.exists():
        merge(train_root, [out / "train-single", out / "train-multi"])
    t_render = time.perf_counter() - t_start
    reserve = 90.0  # seconds kept for prediction and evaluation
    budget_s = max(30.0, budget_min * 60 - t_render - reserve)
    model = trainer(train_root, "train_pbr", phi=phi, out=out / "run", seed=seed, threads=threads, progress=progress)
    hist = model.fit(epochs=10_000, budget_s=budget_s)
    t_train = time.perf_counter() - t_start - t_render
    rep = {"engine": engine, "image_size": [W, H], "samples": spp, "network_input": list(model.size), "phi": phi,
           "train_images": len(model.ds), "epochs": model.epoch, "steps": model.step,
           "final_loss": hist[-1]["loss"] if hist else None, "render_s": t_render, "train_s": t_train}
    for name in ("test-single", "test-multi"):
        csv = out / f"effpose_hwangmod-test-{name.split('-')[1]}.csv"
        pr = predict(out / "run", out / name, "test", csv, threads=threads)
        rep[f"{name}_fps"] = pr["fps"]
        gt = load_split(out / name, "test")
        res = load_results(csv) if pr["detections"] else []
        if name == "test-single":
            ev = evaluate_poses(res, gt, vsd=False)
            rep["single_accuracy"] = ev["accuracy"]
            rep["single_bop19"] = ev["bop19"]
            rep["ADD-S@10%"] = ev["accuracy"].get("mean", {}).get("ADD-S", 0.0)
        else:
            rp = evaluate_ripeness(res, gt)
            rep["ripeness_accuracy"] = rp["accuracy"]
            rep["ripeness_detection_recall"] = rp["detection_recall"]
            rep["ripeness_confusion"] = rp["confusion"]
    rep["fps"] = min(rep["test-single_fps"] or 0, rep["test-multi_fps"] or 0)
    rep["total_s"] = time.perf_counter() - t_start
    (out / "report.json").write_text(json.dumps(rep, indent=1, default=float))
    return rep


def format_report(rep: dict) -> str:
    acc = "-" if rep.get("ripeness_accuracy") is None else f"{100 * rep['ripeness_accuracy']:.1f}%"
    rec = "-" if rep.get("ripeness_detection_recall") is None else f"{100 * rep['ripeness_detection_recall']:.1f}%"
    return "\n".join([
        f"data: {rep['engine']} {rep['image_size'][0]}x{rep['image_size'][1]}, {rep['train_images']} training images; "
        f"network phi={rep['phi']} at {rep['network_input'][0]}x{rep['network_input'][1]}, {rep['epochs']} epochs "
        f"({rep['train_s'] / 60:.1f} min)",
        f"single-fruit test: ADD-S@10% {rep['ADD-S@10%']:.1f}%  (target >= 90%)",
        f"multi-fruit test: ripeness accuracy {acc} on matched fruit (target >= 97.5%), detection recall {rec}",
        f"inference: {rep['fps']:.1f} FPS on {rep['network_input'][0]}x{rep['network_input'][1]} (target >= 17)",
        f"total {rep['total_s'] / 60:.1f} min",
    ])
