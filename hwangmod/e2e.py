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

from hwangmod.core.errors import HwangmodError

REPO = Path(__file__).resolve().parents[1]
SINGLE_TEST_INSTANCES = 300  # single-fruit test instances for a +-3-point 95 % interval on ADD-S@10 % near 90 %
ALL_FRUIT_MIN_VISIB = 0.5  # ripeness_accuracy_all counts every GT fruit at least this visible


def wilson_interval(k: int, n: int, z: float = 1.96) -> list[float] | None:
    """The 95 % Wilson score interval of a rate k / n, in percent (None for n = 0)."""
    if n == 0:
        return None
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5 / (1 + z * z / n)
    return [100 * max(0.0, c - h), 100 * min(1.0, c + h)]


def adds_at_10(instances: list[dict]) -> dict:
    """ADD-S@10 % pooled over instances (each counts once, whatever its class): percent, count, interval."""
    from hwangmod.evaluate.poses import ADD_FRACTION

    k = sum(r["adi"] < ADD_FRACTION * r["diameter"] for r in instances)
    n = len(instances)
    return {"value": 100 * k / n if n else 0.0, "instances": n, "ci95": wilson_interval(k, n)}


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
denoiser = "none"
light_bounces = 4
[depth_noise]
enabled = true
""")
    return path


def run_e2e(out="out/e2e", budget_min: float = 15.0, seed: int = 0, threads: int = 2, scenes: int | None = None,
            engine: str | None = None, phi: int = 1, progress: bool = True, *, trainer, predict,
            input: str = "rgbd", device: str = "auto") -> dict:
    """Render, train, predict, evaluate (see the module docstring) -> the report (also OUT/report.json).

    ``trainer(root, split, phi=, out=, seed=, threads=, progress=, input=, device=)`` must offer
    ``fit(epochs=, budget_s=)`` -> history, ``size``, ``ds``, ``epoch``, ``step`` and ``device``;
    ``predict(run_dir, dataset, split, csv, threads=, depth_fit=)`` writes a BOP19 results CSV and returns
    {"fps", "detections", ...}; ``depth_fit`` None is the model's own way (refit t from depth for rgbd
    models), True / False force it. Every data set carries depth_noisy (the D435 model): rgbd trains on it.
    The headline keys come from the model's own way; ``variants`` holds the ADD-S figures of both ways."""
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
    # 2 views per scene; ~2 % of single fruit fall under visib 0.1 (a measured run: 294 of 300), hence 10 % more
    n_test_single = n_test if scenes else max(n_test, -(-SINGLE_TEST_INSTANCES * 11 // 20))
    W, H, spp = 160, 120, 8
    parts = {}
    for name, preset, n, s, split in (("train-single", "single", n_train, seed + 1, "train_pbr"),
                                      ("train-multi", "volume", n_train, seed + 2, "train_pbr"),
                                      ("test-single", "single", n_test_single, seed + 101, "test"),
                                      ("test-multi", "volume", n_test, seed + 102, "test")):
        job = _job(out / f"{name}.toml", preset, out / name, n, s, split, engine, W, H, spp)
        parts[name] = render_job(job, progress=progress)
    train_root = out / "train"
    if not train_root.exists():
        merge(train_root, [out / "train-single", out / "train-multi"])
    t_render = time.perf_counter() - t_start
    reserve = 90.0  # seconds kept for prediction and evaluation
    budget_s = max(30.0, budget_min * 60 - t_render - reserve)
    model = trainer(train_root, "train_pbr", phi=phi, out=out / "run", seed=seed, threads=threads, progress=progress,
                    input=input, device=device)
    hist = model.fit(epochs=10_000, budget_s=budget_s)
    t_train = time.perf_counter() - t_start - t_render
    rep = {"input": input, "device": str(getattr(model, "device", "cpu")),
           "engine": engine, "image_size": [W, H], "samples": spp, "network_input": list(model.size), "phi": phi,
           "train_images": len(model.ds), "epochs": model.epoch, "steps": model.step,
           "final_loss": hist[-1]["loss"] if hist else None, "render_s": t_render, "train_s": t_train}
    own = "network+depth_fit" if input == "rgbd" else "network"
    rep["depth_fit"] = own != "network"
    rep["variants"] = {}
    for variant, fit in (("network", False), ("network+depth_fit", True)):
        rep["variants"][variant] = v = {}
        for name in ("test-single", "test-multi"):
            csv = out / f"effpose_hwangmod-test-{name.split('-')[1]}{'' if variant == own else '-' + variant}.csv"
            pr = predict(out / "run", out / name, "test", csv, threads=threads, depth_fit=fit)
            ev = _evaluate(csv, pr, out / name, multi=name == "test-multi" and variant == own)
            v[name] = {"ADD-S@10%": ev["adds"]["value"], "ADD-S@10%_ci95": ev["adds"]["ci95"],
                       "instances": ev["adds"]["instances"], "fps": pr["fps"]}
            if variant != own:
                continue
            rep[f"{name}_fps"] = pr["fps"]
            if name == "test-single":
                rep["single_accuracy"], rep["single_bop19"] = ev["poses"]["accuracy"], ev["poses"]["bop19"]
                rep["ADD-S@10%"], rep["ADD-S@10%_instances"], rep["ADD-S@10%_ci95"] = (
                    ev["adds"]["value"], ev["adds"]["instances"], ev["adds"]["ci95"])
            else:
                rep["ADD-S@10%_multi"], rep["ADD-S@10%_multi_instances"] = ev["adds"]["value"], ev["adds"]["instances"]
                rep.update(ev["ripeness"])
    rep["fps"] = min(rep["test-single_fps"] or 0, rep["test-multi_fps"] or 0)
    rep["total_s"] = time.perf_counter() - t_start
    (out / "report.json").write_text(json.dumps(rep, indent=1, default=float))
    return rep


def _evaluate(csv, pr: dict, dataset, multi: bool) -> dict:
    """One prediction CSV on its test set -> {poses (evaluate_poses), adds (pooled ADD-S@10 %), ripeness
    (the report's ripeness and detection keys; multi-fruit sets only)}."""
    from hwangmod.evaluate.data import load_split
    from hwangmod.evaluate.poses import evaluate_poses
    from hwangmod.evaluate.results import load_results
    from hwangmod.evaluate.ripeness import evaluate_ripeness

    gt = load_split(dataset, "test")
    res = load_results(csv) if pr["detections"] else []
    ev = evaluate_poses(res, gt, vsd=False)
    out = {"poses": ev, "adds": adds_at_10(ev["instances"]), "ripeness": {}}
    if multi:
        rp = evaluate_ripeness(res, gt)
        rp_all = evaluate_ripeness(res, gt, min_visib=ALL_FRUIT_MIN_VISIB)
        out["ripeness"] = {"ripeness_accuracy": rp["accuracy"], "detection_recall": rp["detection_recall"],
                           "detection_precision": rp["detection_precision"], "ripeness_confusion": rp["confusion"],
                           "ripeness_accuracy_all": rp_all["all_correct_rate"],
                           "ripeness_accuracy_all_fruit": rp_all["gt_fruit"]}
    return out


CROSS_TRAIN = ("orchard", "volume")
CROSS_TEST = ("orchard", "volume", "single", "canopy")


def run_cross_domain(out="out/e2e-cross", train_presets=CROSS_TRAIN, test_presets=CROSS_TEST, train_scenes: int = 150,
                     test_scenes: int = 40, steps: int = 1500, seed: int = 0, threads: int = 2, engine: str | None = None,
                     phi: int = 1, input: str = "rgbd", device: str = "auto", progress: bool = True, *, trainer,
                     predict) -> dict:
    """What each randomisation buys: one model per training preset, the same number of training steps each
    (a fair budget whatever else the machine does), every model on every test preset. Cells: pooled
    ADD-S@10 % over every GT (visib >= 0.1), detection recall and precision, found-and-right ripeness over
    fruit with visib >= 0.5. -> {"table": {train: {test: cell}}, ...}, also OUT/cross_domain.json."""
    from hwangmod.farm.runner import render_job

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    engine = engine or ("cycles" if importlib.util.find_spec("bpy") else "raster")
    W, H, spp = 160, 120, 8
    t0 = time.perf_counter()
    render_s = {}
    for k, (role, presets, n) in enumerate((("test", test_presets, test_scenes), ("train", train_presets, train_scenes))):
        for i, preset in enumerate(presets):
            name = f"{role}-{preset}"
            t = time.perf_counter()
            render_job(_job(out / f"{name}.toml", preset, out / name, n, seed + 200 + 100 * k + i,
                            "test" if role == "test" else "train_pbr", engine, W, H, spp), progress=progress)
            render_s[name] = time.perf_counter() - t
    table, train_s = {}, {}
    for preset in train_presets:
        t = time.perf_counter()
        model = trainer(out / f"train-{preset}", "train_pbr", phi=phi, out=out / f"run-{preset}", seed=seed,
                        threads=threads, progress=progress, input=input, device=device)
        model.fit(epochs=10_000, max_steps=steps)
        train_s[preset] = time.perf_counter() - t
        table[preset] = {}
        for test in test_presets:
            csv = out / f"effpose_{preset}-on-{test}.csv"
            pr = predict(out / f"run-{preset}", out / f"test-{test}", "test", csv, threads=threads, depth_fit=None)
            ev = _evaluate(csv, pr, out / f"test-{test}", multi=True)
            table[preset][test] = {"ADD-S@10%": ev["adds"]["value"], "ADD-S@10%_ci95": ev["adds"]["ci95"],
                                   "instances": ev["adds"]["instances"], **{k: ev["ripeness"][k] for k in (
                                       "detection_recall", "detection_precision", "ripeness_accuracy_all")}}
    rep = {"table": table, "input": input, "engine": engine, "image_size": [W, H], "samples": spp, "phi": phi,
           "steps": steps, "train_scenes": train_scenes, "test_scenes": test_scenes, "render_s": render_s,
           "train_s": train_s, "total_s": time.perf_counter() - t0}
    (out / "cross_domain.json").write_text(json.dumps(rep, indent=1, default=float))
    return rep


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def format_report(rep: dict) -> str:
    ci = rep.get("ADD-S@10%_ci95")
    ci = f", 95 % interval {ci[0]:.1f}-{ci[1]:.1f}%" if ci else ""
    return "\n".join([
        f"data: {rep['engine']} {rep['image_size'][0]}x{rep['image_size'][1]}, {rep['train_images']} training images; "
        f"network phi={rep['phi']} at {rep['network_input'][0]}x{rep['network_input'][1]}, input {rep['input']}, "
        f"{rep['device']}, {rep['epochs']} epochs ({rep['train_s'] / 60:.1f} min)",
        f"single-fruit test: ADD-S@10% {rep['ADD-S@10%']:.1f}% over {rep['ADD-S@10%_instances']} instances{ci}"
        f"  (target >= 90%)",
        f"multi-fruit test: ADD-S@10% {rep['ADD-S@10%_multi']:.1f}% over {rep['ADD-S@10%_multi_instances']} instances; "
        f"ripeness accuracy {_pct(rep['ripeness_accuracy'])} on matched fruit (target >= 97.5%); found and right: "
        f"{_pct(rep['ripeness_accuracy_all'])} of {rep['ripeness_accuracy_all_fruit']} fruit (visib >= "
        f"{ALL_FRUIT_MIN_VISIB}); detection recall {_pct(rep['detection_recall'])}, precision "
        f"{_pct(rep['detection_precision'])}",
        "ADD-S@10% single / multi by way of predicting t: " + "; ".join(
            f"{k} {v['test-single']['ADD-S@10%']:.1f}% / {v['test-multi']['ADD-S@10%']:.1f}%"
            for k, v in rep.get("variants", {}).items()),
        f"inference: {rep['fps']:.1f} FPS on {rep['network_input'][0]}x{rep['network_input'][1]} (target >= 17)",
        f"total {rep['total_s'] / 60:.1f} min",
    ])
