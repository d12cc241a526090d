"""One job scene through the pipeline: sample -> build -> render each view (depth noise, camera effects)
-> annotate -> write -> rename into place.

The job-free layers take explicit arguments that this module reads from the job: the sampler
(:func:`hwangmod.scene.sampler.sample_scene`, from ``JobSpec.sampling()``), the engine
(:class:`hwangmod.scene.spec.Engine`), the depth sensor model and camera effects (:mod:`hwangmod.sensor`),
the annotator (:func:`hwangmod.annotate.masks.annotate_image`) and the BOP writer
(:func:`hwangmod.bop.writer.write_scene`). The loop over scenes, claims and records is
:mod:`hwangmod.farm.runner`'s; what a scene leaves beside the dataset is :mod:`hwangmod.farm.bookkeeping`'s.

Each stage's seconds go to a :class:`StageClock`: wall seconds (``perf_counter``) and this process's CPU
seconds (``process_time``, every thread: Cycles' included), per stage name — ``sample``, ``build``,
``render`` (the engine's RGB render), ``label pass`` (Cycles' separate label render, wall only: its CPU
seconds stay in ``render``), ``depth noise`` and ``effects`` (only when on), ``annotate``, ``write``.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from hwangmod.annotate.masks import DEFAULT_DELTA_MM, annotate_image
from hwangmod.bop import layout
from hwangmod.bop.dataset import save_scene_tracks
from hwangmod.bop.writer import View, write_scene
from hwangmod.core.geometry import model_to_camera
from hwangmod.farm import bookkeeping as bk
from hwangmod.scene.draws import stream_rng
from hwangmod.scene.spec import Engine, RunnerPasses, SceneSpec
from hwangmod.sensor import effects


class StageClock:
    """Seconds per stage: ``wall`` and ``cpu`` ({stage: s}, summed over scenes); ``with clock("build"):``."""

    def __init__(self, wall=None, cpu=None):
        self.wall = defaultdict(float) if wall is None else wall
        self.cpu = defaultdict(float) if cpu is None else cpu

    @contextmanager
    def __call__(self, stage: str):
        t, c = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.wall[stage] += time.perf_counter() - t
            self.cpu[stage] += time.process_time() - c


def render_scene(k: int, spec, assets, engine: Engine, split_dir: Path, classes, clock: StageClock, marker,
                 replace: bool = False) -> None:
    """Sample, render, annotate and write job scene k into ``split_dir/<k:06d>`` (atomically).
    ``classes``: the job's ClassMap (``JobSpec.classes()``); ``marker``: the progress marker;
    ``replace``: a complete folder of another job is there (``render --force``) and is swapped out."""
    from hwangmod.scene.sampler import sample_scene

    marker.set(k, "sample")
    with clock("sample"):
        scene = sample_scene(spec.preset, spec.sampling(), assets, k)
    marker.set(k, "build")
    with clock("build"):
        engine.build(scene, assets)
    passes = render_views(k, spec, scene, engine, clock, marker)
    marker.set(k, "write")
    with clock("annotate"):
        views = annotate_views(scene, passes, {o: s.mesh for o, s in assets.models.items()}, spec.annotate)
        for v, p in zip(views, passes):  # the job's JPEG quality, or the camera effects' per-image one
            v.jpeg_quality = p.get("jpeg_quality") or spec.render["jpeg_quality"]
    with clock("write"):
        write_scene_folder(split_dir, k, spec, scene, views, classes.restrict(assets.models), replace)


def render_views(k: int, spec, scene: SceneSpec, engine: Engine, clock: StageClock, marker) -> list[RunnerPasses]:
    """Every view of a built scene: the engine's passes, then the job's depth noise and camera effects
    (which record their parameters in ``scene["views"][i]["effects"]``); ``rgb_linear`` dropped."""
    fx_rng = stream_rng(spec.job["seed"], k, "camera_effects") if effects.enabled(spec.effects) else None
    passes = []
    for i, view in enumerate(scene["views"]):
        marker.set(k, "render", i)
        label_s = engine.label_seconds
        with clock("render"):
            p = engine.render_view(view)
        label_s = engine.label_seconds - label_s  # Cycles' label render: its own stage
        clock.wall["render"] -= label_s
        clock.wall["label pass"] += label_s
        if spec.depth_noise["enabled"]:
            with clock("depth noise"):
                p["depth_noisy_mm"] = depth_noise(spec, p["depth_mm"], view["cycles_seed"])
        if fx_rng is not None:
            with clock("effects"):
                apply_camera_effects(spec.effects, fx_rng, scene, i, p)
        p.pop("rgb_linear", None)  # 3.7 MB a 640x480 view: not kept for the whole scene
        passes.append(p)
    return passes


def depth_noise(spec, depth_mm: np.ndarray, seed: int) -> np.ndarray:
    """The job's ``[depth_noise]`` RealSense model applied to a view's depth (mm), seeded by the view."""
    from hwangmod.sensor.depth_noise import realsense_d435

    dn = {k: v for k, v in spec.depth_noise.items() if k != "enabled"}
    return realsense_d435(depth_mm, spec.camera["fx"], np.random.default_rng(seed), **dn)


def apply_camera_effects(cfg: dict, rng, scene: dict, i: int, p: RunnerPasses) -> None:
    """Draw view i's effect parameters (recorded in ``scene["views"][i]["effects"]``), replace the pass's
    rgb by the processed image and set its JPEG quality. Labels (depth, index) are left as they are."""
    from hwangmod.render.exr import linear_to_srgb8, srgb8_to_linear

    views = scene["views"]
    params = effects.sample_effects(cfg, rng, sequence=bool(scene.get("sequence")))
    motion = effects.frame_motion(views, i) if "shutter" in params else None
    rgb_linear = p["rgb_linear"] if "rgb_linear" in p else srgb8_to_linear(p["rgb"])  # an engine without it
    lin = effects.apply_effects(rgb_linear, p["depth_mm"], params, scene["image"]["K"], motion)
    p["rgb"] = linear_to_srgb8(lin)
    p["jpeg_quality"] = params.get("jpeg_quality")
    views[i]["effects"] = params


def fruit_poses(fruits, view) -> list[tuple]:
    """[(obj_id, R_m2c, t_m2c)] of a SceneSpec's fruit in a view's camera frame (mm)."""
    return [(f["obj_id"], *model_to_camera(view["R_w2c"], view["t_w2c"], f["R"], f["t"])) for f in fruits]


def annotate_views(scene: dict, passes: list[RunnerPasses], models: dict, annotate_cfg: dict) -> list[View]:
    """The writer's views of a rendered scene: each view's fruit annotated from its passes (rgb, depth_mm,
    index, optional depth_noisy_mm); ``models``: {obj_id: MeshData}; ``annotate_cfg``: the job's [annotate].
    Each instance carries its fruit's ``appearance["ripeness"]`` (scene_gt's extra key)."""
    im = scene["image"]
    K, W, H = np.asarray(im["K"], float), im["width"], im["height"]
    out = []
    ripeness = [f.get("appearance", {}).get("ripeness") for f in scene["fruits"]]
    for view, p in zip(scene["views"], passes):
        inst = annotate_image(K, W, H, fruit_poses(scene["fruits"], view), models, p["index"], p["depth_mm"],
                              annotate_cfg.get("visibility", "instance"), annotate_cfg.get("delta_mm", DEFAULT_DELTA_MM))
        for i, r in zip(inst, ripeness):  # scene_gt's "ripeness" (None for a spec without it: not written)
            i.ripeness = r
        out.append(View(p["rgb"], p["depth_mm"], inst, view["R_w2c"], view["t_w2c"], p.get("depth_noisy_mm")))
    return out


def write_scene_folder(split_dir: Path, k: int, spec, scene: dict, views: list[View], obj_ids,
                       replace: bool = False) -> None:
    """Write scene k (its BOP files, its SceneSpec with ``made_with``, a sequence's track ids) into a
    temporary folder and rename it to ``split_dir/<k:06d>``; a folder another process finished first
    (identical content) is kept. ``replace``: swap out the complete folder there (``--force``)."""
    from hwangmod.scene.spec import save_spec

    j = spec.job
    tmp = bk.tmp_scene_dir(split_dir, k)
    dest = split_dir / layout.scene_name(k)
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        write_scene(tmp, j["split"], j["dataset"], scene["image"]["K"], spec.render["depth_scale"], views, obj_ids,
                    spec.annotate["min_visib_fract"])
        sl = layout.SceneLayout(tmp, j["split"])
        save_spec(sl.scene_spec, {**scene, bk.MADE_WITH: bk.made_with(spec)})
        if scene.get("sequence"):
            save_scene_tracks(sl, scene["sequence"]["trajectory"], range(len(views)),
                              [f["obj_id"] for f in scene["fruits"]])
        if replace and dest.is_dir():  # --force over a scene of another job: swap, then drop the old one
            old = bk.tmp_scene_dir(split_dir, k, "-old")
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
            tmp = None
        try:
            if tmp is not None:
                os.replace(tmp, dest)
        except OSError:
            if not dest.is_dir():
                raise
            shutil.rmtree(tmp)  # another process finished the same scene first (identical content)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
