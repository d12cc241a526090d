"""``hwangmod e2e``: the end-to-end proof that a model trained on hwangmod data works.

Renders a training set (single-fruit scenes and scenes of ``--preset``: orchard, the product's default, or
volume) and held-out test sets of both with other seeds (:func:`part_seeds`: training and test job seeds
never meet), merges the training parts, trains the bundled EfficientPose for the time budget or exactly
``--steps`` steps, predicts the test sets and evaluates: ADD-S@10 %, the stem-axis error and the
translation error (and the rest of the accuracy table) on single-fruit scenes, the same plus detection and
ripeness on the preset's scenes, inference FPS; with ``--real-test`` the detection figures on real photos
(:mod:`hwangmod.evaluate.real`). Every rate has its population beside it (``populations``); CPU seconds
per phase and the machine's load average say what the run had. Prints one report and writes
OUT/report.json. Images are rendered at the preset's :data:`RENDER_SIZE` (``render_size`` overrides). Cycles
renders when bpy is installed (the raster engine otherwise, and the report says so).

The harness is model-agnostic and imports farm and evaluate only: the model comes in as ``trainer``
(a class like :class:`hwangmod.pose.train.Trainer`), ``predict`` (like
:func:`hwangmod.pose.predict.predict_split`) and ``predict_images`` (like
:func:`hwangmod.pose.predict.predict_images`). ``hwangmod e2e`` (:mod:`hwangmod.pose.cli`) passes the bundled
EfficientPose, so pose imports e2e and never the other way round.
"""

from __future__ import annotations

import importlib.util
import json
import os
import resource
import threading
import time
from pathlib import Path

from hwangmod.core.errors import HwangmodError

CHECKOUT = Path(__file__).resolve().parents[1]  # a source checkout: its scenes/ and meshes/ beside the package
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


def asset_root(assets=None) -> Path:
    """The folder whose ``scenes/`` (the presets) and ``meshes/models``, ``meshes/occluders`` the proof renders
    from: ``assets`` when given, else the source checkout this hwangmod runs from. An installed wheel ships
    neither, so there (or for a folder that lacks one of them) it is one line naming what to pass."""
    root = Path(assets) if assets is not None else CHECKOUT
    need = [root / "scenes", root / "meshes" / "models", root / "meshes" / "occluders"]
    missing = [p for p in need if not p.is_dir()]
    if missing:
        where = f"{root} has no {missing[0].relative_to(root)}/" if assets is not None else \
            "this hwangmod is not a source checkout (no scenes/ and meshes/ beside the package)"
        raise HwangmodError(f"{where}: pass --assets DIR, a hwangmod checkout (or a copy of its scenes/ and "
                            "meshes/ folders)")
    return root


def _job(path: Path, preset: str, out: Path, scenes: int, seed: int, split: str, engine: str, w: int, h: int, spp: int,
         root: Path = CHECKOUT):
    """Write one rendered part's job spec (through the one job-TOML builder) -> its path. ``root``: see
    :func:`asset_root`."""
    from hwangmod.farm.job import job_toml

    path.write_text(job_toml(
        job={"name": path.stem, "split": split, "scenes": scenes, "views": 2, "seed": seed,
             "scene": root / "scenes" / f"{preset}.toml", "output": out, "models": root / "meshes" / "models",
             "occluders": root / "meshes" / "occluders"},
        render={"engine": engine, "width": w, "height": h, "samples": spp, "adaptive_threshold": 0.0,
                "denoiser": "none", "light_bounces": 4},
        depth_noise={"enabled": True}))
    return path


E2E_PRESETS = ("orchard", "volume")  # --preset: the multi-fruit domain trained and tested (orchard: the default)
# the rendered image (W, H) px per --preset (--render-size overrides); the stem stage crops the full-resolution
# image (docs/benchmarks.md, issue 29)
# 320x240, seen at its own scale (NATIVE_ABOVE): at 160x120 the hedgerow's median fruit is 6 px (two thirds under
# 8 px) and 600 steps found 12 % of it, at 320x240 30 %; the volume's recall 0.75 -> 0.89, found-and-right
# ripeness 0.81 -> 0.96 (docs/benchmarks.md, issue 29)
RENDER_SIZE = {"orchard": (320, 240), "volume": (320, 240)}
# a render with a longer side than this is seen by the detector at its own scale (long_side = its long side)
# and trained on windows of the phi's own input size (crop "auto"): more pixels per fruit, the same CPU per step
NATIVE_ABOVE = 160
SPP = 8
# training scenes per budget-minute as a share of 10 (multi-fruit, single-fruit), and test-multi scenes as a share of
# 2: at 320x240 a hedgerow scene (the orchard default) costs ~27 CPU s to sample, build and render (8 spp, 2 views;
# ~19 s wall on 2 cores), a volume scene ~2 s wall, a single-fruit one ~1.1 s wall (docs/benchmarks.md). 150 + 150
# volume training scenes took 7.8 of a 15-minute budget's minutes to render; these shares keep the render near
# half of it for the volume and leave the hedgerow what it can; the single-fruit test set keeps >= 300 instances
SCENE_SHARE = {"orchard": 0.1, "volume": 0.5}
SINGLE_SHARE = {"orchard": 0.4, "volume": 0.5}
MULTI_TEST_SHARE = {"orchard": 0.2, "volume": 1.0}  # volume: 30 test scenes (~390 fruit); hedgerow: the minimum 10
ROLE_SEED = {"train-single": 1, "train-multi": 2, "test-single": 3, "test-multi": 4}  # job seed = 4 e2e-seed + this


def part_seeds(seed: int) -> dict[str, int]:
    """The job seed of each rendered part: 4·seed + 1, 2 (training) and 4·seed + 3, 4 (test), so no e2e seed's
    training job ever has the seed of any e2e seed's test job (the residues mod 4 differ)."""
    if seed < 0:
        raise HwangmodError(f"--seed must be a whole number 0 or more, got {seed}")
    return {k: 4 * int(seed) + v for k, v in ROLE_SEED.items()}


def _render_size(size, preset) -> tuple[int, int]:
    """``size`` (W, H) or "WxH" (None: the preset's :data:`RENDER_SIZE`) -> (W, H), each 32 to 4096 px."""
    if size is None:
        return RENDER_SIZE[preset]
    try:
        W, H = (int(v) for v in (size.lower().split("x") if isinstance(size, str) else size))
    except (ValueError, TypeError):
        raise HwangmodError(f"--render-size must be WxH in pixels (e.g. 320x240), got {size!r}") from None
    if not (32 <= W <= 4096 and 32 <= H <= 4096):
        raise HwangmodError(f"--render-size must be 32 to 4096 px each way, got {W}x{H}")
    return W, H


def cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and of its finished child processes (Blender renders)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


class LoadMonitor:
    """The machine's 1-minute load average, sampled every ``every`` s in a thread while a run lasts:
    ``summary()`` -> {mean, max, samples, start (1, 5, 15 min), end, cores}."""

    def __init__(self, every: float = 5.0):
        self.every, self.samples, self._stop = every, [], threading.Event()
        self.start = list(os.getloadavg())
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while True:
            self.samples.append(os.getloadavg()[0])
            if self._stop.wait(self.every):
                return

    def summary(self) -> dict:
        self._stop.set()
        self._t.join()
        s = self.samples
        return {"mean_1min": sum(s) / len(s), "max_1min": max(s), "samples": len(s), "every_s": self.every,
                "start": self.start, "end": list(os.getloadavg()), "cores": os.cpu_count()}


class _Phases:
    """CPU and wall seconds per phase (render, train, predict, evaluate, real_test)."""

    def __init__(self):
        self.cpu, self.wall = {}, {}

    def __call__(self, name):
        ph = self

        class _Ctx:
            def __enter__(self):
                self.c, self.w = cpu_seconds(), time.perf_counter()

            def __exit__(self, *exc):
                ph.cpu[name] = ph.cpu.get(name, 0.0) + cpu_seconds() - self.c
                ph.wall[name] = ph.wall.get(name, 0.0) + time.perf_counter() - self.w

        return _Ctx()


POPULATIONS = {
    "ADD-S@10%": "test-single: every valid GT instance (BOP19 targets, visib_fract >= 0.1), unmatched = wrong",
    "ADD-S@10%_multi": "test-multi (the preset's scenes): every valid GT instance (visib_fract >= 0.1)",
    "stem_axis_err_deg": "test-single; median/p90 over matched GT instances, within_15 (%) over every valid GT",
    "t_err_mm": "test-single; median/p90 over matched GT instances, within_10pct_diameter (%) over every valid GT",
    "detection_recall": "test-multi: matched / GT fruit with visib_fract >= 0.1 (IoU >= 0.5 of projected boxes)",
    "detection_precision": "test-multi: matched / detections (score >= 0.3) not matched to a GT below visib 0.1",
    "ripeness_accuracy": "test-multi: right class / matched fruit (visib_fract >= 0.1)",
    "ripeness_accuracy_all": f"test-multi: found and right / every GT fruit with visib_fract >= {ALL_FRUIT_MIN_VISIB}",
}


def run_e2e(out="out/e2e", budget_min: float = 15.0, seed: int = 0, threads: int = 2, scenes: int | None = None,
            engine: str | None = None, phi: int = 1, progress: bool = True, *, trainer, predict,
            input: str | None = None, device: str = "auto", preset: str = "orchard", steps: int | None = None,
            real_test=None, predict_images=None, assets=None, render_size=None) -> dict:
    """Render, train, predict, evaluate (see the module docstring) -> the report (also OUT/report.json).

    ``trainer(root, split, phi=, out=, seed=, threads=, progress=, input=, device=)`` (and, for a render
    longer than :data:`NATIVE_ABOVE` px, ``long_side=`` its long side and ``crop="auto"``) must offer
    ``fit(epochs=, budget_s=, max_steps=)`` -> history, ``size``, ``ds``, ``epoch``, ``step`` and ``device``
    (and may offer ``check_device(device)``, called before anything is rendered);
    ``predict(run_dir, dataset, split, csv, threads=, depth_fit=)`` writes a BOP19 results CSV and returns
    {"fps", "detections", ...}; ``depth_fit`` None is the model's own way (refit t from depth for rgbd
    models), True / False force it. Every data set carries depth_noisy (the D435 model): rgbd trains on it.
    The headline keys come from the model's own way; ``variants`` holds the ADD-S figures of both ways.
    ``preset``: the multi-fruit scenes (train-multi, test-multi); ``steps``: train exactly that many steps
    (load-independent) instead of the time budget; ``render_size``: (W, H) px of every rendered image
    (default :data:`RENDER_SIZE` of the preset). ``real_test``: a folder of real photos with COCO boxes
    (:mod:`hwangmod.evaluate.real`), predicted with ``predict_images(run_dir, [(path, K)], threads=)`` ->
    per photo [(obj_id, score, box)]; photos carry no depth, so ``input`` defaults to rgb with it (rgbd else)."""
    from hwangmod.farm.merge import merge
    from hwangmod.farm.runner import render_job

    if budget_min <= 0:
        raise HwangmodError(f"--budget-min must be positive, got {budget_min}")
    if preset not in E2E_PRESETS:
        raise HwangmodError(f"--preset must be one of {', '.join(E2E_PRESETS)}, got {preset!r}")
    if steps is not None and steps < 1:
        raise HwangmodError(f"--steps must be at least 1, got {steps}")
    W, H = _render_size(render_size, preset)
    check_device = getattr(trainer, "check_device", None)
    if check_device is not None:  # --device checked before minutes of rendering, not after them
        check_device(device)
    root = asset_root(assets)
    if real_test is not None:
        from hwangmod.evaluate.real import load_photos

        photos = load_photos(real_test)  # checked before anything is rendered
        if input == "rgbd":
            raise HwangmodError("--real-test photos carry no depth, so an rgbd model cannot run on them: use "
                                "--input rgb (the default with --real-test)")
        input = "rgb"
    input = input or "rgbd"
    seeds = part_seeds(seed)
    t_start = time.perf_counter()
    phases, load = _Phases(), LoadMonitor()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    engine = engine or ("cycles" if importlib.util.find_spec("bpy") else "raster")
    n_train = scenes or max(20, int(10 * budget_min * SINGLE_SHARE[preset]))
    n_test = max(10, (scenes or int(10 * budget_min)) // 5)
    # the multi-fruit scenes: as many per budget-minute as keep the render's share of the budget (--scenes wins)
    n_multi = scenes or max(20, int(10 * budget_min * SCENE_SHARE[preset]))
    n_test_multi = max(10, (scenes or int(10 * budget_min * MULTI_TEST_SHARE[preset])) // 5)
    # 2 views per scene; ~2 % of single fruit fall under visib 0.1 (a measured run: 294 of 300), hence 10 % more
    n_test_single = n_test if scenes else max(n_test, -(-SINGLE_TEST_INSTANCES * 11 // 20))
    spp = SPP
    with phases("render"):
        for name, pre, n, split in (("train-single", "single", n_train, "train_pbr"),
                                    ("train-multi", preset, n_multi, "train_pbr"),
                                    ("test-single", "single", n_test_single, "test"),
                                    ("test-multi", preset, n_test_multi, "test")):
            job = _job(out / f"{name}.toml", pre, out / name, n, seeds[name], split, engine, W, H, spp, root)
            render_job(job, progress=progress)
        train_root = out / "train"
        if not train_root.exists():
            merge(train_root, [out / "train-single", out / "train-multi"])
    t_render = time.perf_counter() - t_start
    reserve = 90.0  # seconds kept for prediction and evaluation
    budget_s = None if steps else max(30.0, budget_min * 60 - t_render - reserve)
    with phases("train"):
        native = {"long_side": max(W, H), "crop": "auto"} if max(W, H) > NATIVE_ABOVE else {}
        model = trainer(train_root, "train_pbr", phi=phi, out=out / "run", seed=seed, threads=threads,
                        progress=progress, input=input, device=device, **native)
        hist = model.fit(epochs=10_000, budget_s=budget_s, max_steps=steps)
    t_train = time.perf_counter() - t_start - t_render
    rep = {"preset": preset, "input": input, "device": str(getattr(model, "device", "cpu")), "seed": seed,
           "seeds": seeds, "engine": engine, "image_size": [W, H], "samples": spp,
           "network_input": list(model.size), "train_crop": getattr(model, "crop", None), "phi": phi, "threads": threads,
           "train_images": len(model.ds), "epochs": model.epoch, "steps": model.step, "steps_asked": steps,
           "stem_stage": getattr(model, "stem_info", None),
           "budget_s": budget_s, "final_loss": hist[-1]["loss"] if hist else None, "render_s": t_render,
           "train_s": t_train}
    own = "network+depth_fit" if input == "rgbd" else "network"
    rep["depth_fit"] = own != "network"
    rep["variants"] = {}
    for variant, fit in (("network", False), ("network+depth_fit", True)):
        rep["variants"][variant] = v = {}
        for name in ("test-single", "test-multi"):
            csv = out / f"effpose_hwangmod-test-{name.split('-')[1]}{'' if variant == own else '-' + variant}.csv"
            with phases("predict"):
                pr = predict(out / "run", out / name, "test", csv, threads=threads, depth_fit=fit)
            with phases("evaluate"):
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
                rep["stem_axis_err_deg"], rep["t_err_mm"] = ev["poses"]["stem_axis_err_deg"], ev["poses"]["t_err_mm"]
            else:
                rep["ADD-S@10%_multi"], rep["ADD-S@10%_multi_instances"] = ev["adds"]["value"], ev["adds"]["instances"]
                rep["ADD-S@10%_multi_ci95"] = ev["adds"]["ci95"]
                rep["multi_bop19"] = ev["poses"]["bop19"]
                rep["stem_axis_err_deg_multi"] = ev["poses"]["stem_axis_err_deg"]
                rep["t_err_mm_multi"] = ev["poses"]["t_err_mm"]
                rep.update(ev["ripeness"])
    rep["fps"] = min(rep["test-single_fps"] or 0, rep["test-multi_fps"] or 0)
    if real_test is not None:
        from hwangmod.evaluate.real import contact_sheet, evaluate_photos

        with phases("real_test"):
            dets = predict_images(out / "run", [(p.path, p.K) for p in photos], threads=threads)
            rep["real_test"] = evaluate_photos(photos, dets)
            rep["real_test"]["input"] = f"{input} (the photos carry no depth)"
            rep["real_test"]["contact_sheet"] = str(contact_sheet(photos, dets, out / "real_test_contact.png"))
    rep["populations"] = {**POPULATIONS, "ripeness_accuracy_all_fruit": "the count behind ripeness_accuracy_all",
                          "ADD-S@10%_instances": "the count behind ADD-S@10%"}
    rep["cpu_s"] = {**phases.cpu, "total": sum(phases.cpu.values())}
    rep["wall_s"] = phases.wall
    rep["load_average"] = load.summary()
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
        out["ripeness"] = {"ripeness_accuracy": rp["accuracy"], "ripeness_accuracy_matched": rp["matched"],
                           "detection_recall": rp["detection_recall"], "detection_recall_gt_fruit": rp["gt_fruit"],
                           "detection_recall_min_visib": rp["min_visib"],
                           "detection_precision": rp["detection_precision"], "ripeness_confusion": rp["confusion"],
                           "ripeness_accuracy_all": rp_all["all_correct_rate"],
                           "ripeness_accuracy_all_fruit": rp_all["gt_fruit"],
                           "ripeness_accuracy_all_min_visib": rp_all["min_visib"]}
    return out


CROSS_TRAIN = ("orchard", "volume")
CROSS_TEST = ("orchard", "volume", "single", "canopy")


def run_cross_domain(out="out/e2e-cross", train_presets=CROSS_TRAIN, test_presets=CROSS_TEST, train_scenes: int = 150,
                     test_scenes: int = 40, steps: int = 1500, seed: int = 0, threads: int = 2, engine: str | None = None,
                     phi: int = 1, input: str = "rgbd", device: str = "auto", progress: bool = True, *, trainer,
                     predict, assets=None, render_size=None) -> dict:
    """What each randomisation buys: one model per training preset, the same number of training steps each
    (a fair budget whatever else the machine does), every model on every test preset. Cells: pooled
    ADD-S@10 % over every GT (visib >= 0.1), detection recall and precision, found-and-right ripeness over
    fruit with visib >= 0.5. -> {"table": {train: {test: cell}}, ...}, also OUT/cross_domain.json."""
    from hwangmod.farm.runner import render_job

    root = asset_root(assets)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    engine = engine or ("cycles" if importlib.util.find_spec("bpy") else "raster")
    W, H = _render_size(render_size, "orchard")  # one size for every preset: the orchard's by default
    spp = SPP
    t0 = time.perf_counter()
    phases, load = _Phases(), LoadMonitor()
    render_s = {}
    for k, (role, presets, n) in enumerate((("test", test_presets, test_scenes), ("train", train_presets, train_scenes))):
        for i, preset in enumerate(presets):
            name = f"{role}-{preset}"
            t = time.perf_counter()
            with phases("render"):
                render_job(_job(out / f"{name}.toml", preset, out / name, n, seed + 200 + 100 * k + i,
                                "test" if role == "test" else "train_pbr", engine, W, H, spp, root), progress=progress)
            render_s[name] = time.perf_counter() - t
    table, train_s = {}, {}
    for preset in train_presets:
        t = time.perf_counter()
        with phases("train"):
            native = {"long_side": max(W, H), "crop": "auto"} if max(W, H) > NATIVE_ABOVE else {}
            model = trainer(out / f"train-{preset}", "train_pbr", phi=phi, out=out / f"run-{preset}", seed=seed,
                            threads=threads, progress=progress, input=input, device=device, **native)
            model.fit(epochs=10_000, max_steps=steps)
        train_s[preset] = time.perf_counter() - t
        table[preset] = {}
        for test in test_presets:
            csv = out / f"effpose_{preset}-on-{test}.csv"
            with phases("predict"):
                pr = predict(out / f"run-{preset}", out / f"test-{test}", "test", csv, threads=threads, depth_fit=None)
            with phases("evaluate"):
                ev = _evaluate(csv, pr, out / f"test-{test}", multi=True)
            table[preset][test] = {"ADD-S@10%": ev["adds"]["value"], "ADD-S@10%_ci95": ev["adds"]["ci95"],
                                   "instances": ev["adds"]["instances"], **{k: ev["ripeness"][k] for k in (
                                       "detection_recall", "detection_precision", "ripeness_accuracy_all")},
                                   "stem_axis_err_deg": ev["poses"]["stem_axis_err_deg"],
                                   "t_err_mm": ev["poses"]["t_err_mm"]}
    rep = {"table": table, "input": input, "engine": engine, "image_size": [W, H], "samples": spp, "phi": phi,
           "steps": steps, "train_scenes": train_scenes, "test_scenes": test_scenes, "render_s": render_s,
           "train_s": train_s, "cpu_s": {**phases.cpu, "total": sum(phases.cpu.values())},
           "load_average": load.summary(), "populations": POPULATIONS, "total_s": time.perf_counter() - t0}
    (out / "cross_domain.json").write_text(json.dumps(rep, indent=1, default=float))
    return rep


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _err(e: dict | None, unit: str, within: str) -> str:
    if not e:
        return "-"
    f = (lambda v: "-" if v is None else f"{v:.1f}")
    return (f"median {f(e['median'])} {unit}, p90 {f(e['p90'])} {unit} ({e['matched']} matched), {within} "
            f"{f(e[within.replace(' ', '_')])}% of {e['instances']}")


def format_report(rep: dict) -> str:
    ci = rep.get("ADD-S@10%_ci95")
    ci = f", 95 % interval {ci[0]:.1f}-{ci[1]:.1f}%" if ci else ""
    cpu, la = rep.get("cpu_s", {}), rep.get("load_average", {})
    steps = f"{rep['steps']} steps" + (" (asked)" if rep.get("steps_asked") else " (time budget)")
    lines = [
        f"data: {rep['engine']} {rep['image_size'][0]}x{rep['image_size'][1]}, {rep['train_images']} training images "
        f"(single + {rep.get('preset', 'volume')}); network phi={rep['phi']} at {rep['network_input'][0]}x"
        f"{rep['network_input'][1]}" + (f" (trained on {rep['train_crop'][0]}x{rep['train_crop'][1]} windows)"
                                         if rep.get("train_crop") else "")
        + f", input {rep['input']}, {rep['device']}, {steps}, {rep['epochs']} epochs",
        f"single-fruit test: ADD-S@10% {rep['ADD-S@10%']:.1f}% over {rep['ADD-S@10%_instances']} instances{ci}",
        f"  stem axis: {_err(rep.get('stem_axis_err_deg'), 'deg', 'within_15')}",
        f"  translation: {_err(rep.get('t_err_mm'), 'mm', 'within_10pct_diameter')}",
        f"{rep.get('preset', 'multi')} test: ADD-S@10% {rep['ADD-S@10%_multi']:.1f}% over "
        f"{rep['ADD-S@10%_multi_instances']} instances; stem {_err(rep.get('stem_axis_err_deg_multi'), 'deg', 'within_15')}",
        f"  detection recall {_pct(rep['detection_recall'])} of {rep.get('detection_recall_gt_fruit', '?')} fruit "
        f"(visib >= 0.1), precision {_pct(rep['detection_precision'])}; ripeness accuracy "
        f"{_pct(rep['ripeness_accuracy'])} on {rep.get('ripeness_accuracy_matched', '?')} matched; found and right: "
        f"{_pct(rep['ripeness_accuracy_all'])} of {rep['ripeness_accuracy_all_fruit']} fruit (visib >= "
        f"{ALL_FRUIT_MIN_VISIB})",
        "ADD-S@10% single / multi by way of predicting t: " + "; ".join(
            f"{k} {v['test-single']['ADD-S@10%']:.1f}% / {v['test-multi']['ADD-S@10%']:.1f}%"
            for k, v in rep.get("variants", {}).items()),
        f"inference: {rep['fps']:.1f} FPS on {rep['network_input'][0]}x{rep['network_input'][1]}",
    ]
    if "real_test" in rep:
        r = rep["real_test"]
        lines.append(f"real photos ({r['photos']}, {r['input']}): recall {_pct(r['recall'])}, precision "
                     f"{_pct(r['precision'])}, AP50 {_pct(r['AP50'])} over {r['gt_boxes']} boxes; predicted "
                     + ", ".join(f"{k} {v}" for k, v in r["predicted_classes"].items()) + f"; {r['contact_sheet']}")
    if cpu:
        lines.append("CPU seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
                     + f"; load average {la.get('mean_1min', 0):.1f} mean, {la.get('max_1min', 0):.1f} max "
                     f"on {la.get('cores')} cores; wall {rep['total_s'] / 60:.1f} min")
    return "\n".join(lines)
