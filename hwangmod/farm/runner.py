"""Render a job scene by scene: sample -> build -> render views -> annotate -> write -> rename.

The glue between the job spec and the job-free layers: the sampler (scene/), the renderer (render/), the
annotator (:func:`hwangmod.annotate.masks.annotate_image`) and the BOP writer (:mod:`hwangmod.bop.writer`)
take explicit arguments that this module reads from the job.

Mapping: job scene k is BOP scene folder ``<split>/<k:06d>`` with image ids 0..views-1 (one job scene per
folder, so a folder never exceeds 1000 images and shards never share a folder). A scene is written into
``<split>/.tmp-<k:06d>-<pid>/`` and renamed into place when complete; it is complete exactly when its
folder exists. A run skips complete scenes and removes stale temporary folders of *its own* scenes, so a
killed run (kill -9 at any moment) resumes where it stopped, and shards of one job can share an output
folder. Book-keeping for ``hwangmod jobs status`` lives in ``<out>/.hwangmod/<split>/`` (timings of done
scenes, the error line of failed ones), never inside scene folders, so it cannot break determinism.

Progress marker: while a run is inside a scene, ``<out>/.hwangmod/<split>/running/<host>-<pid>.json``
says which scene and stage (``sample``, ``build``, ``render`` with its view, ``write``, then ``done``) it is
in, rewritten atomically before each stage. A killed run leaves it behind as the record of where it died
(the next run on that host removes markers of dead processes); a run that ends normally removes its own.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import sys
import time
import traceback
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hwangmod.annotate.masks import DEFAULT_DELTA_MM, annotate_image
from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import load_classes, save_scene_tracks
from hwangmod.bop.writer import View, finalize_split, write_scene
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.classes import ClassMap
from hwangmod.core.errors import HwangmodError, SpecError
from hwangmod.core.geometry import model_to_camera
from hwangmod.farm import bookkeeping as bk
from hwangmod.farm.bookkeeping import STATE_DIR, state_dir  # noqa: F401  (their home; re-exported)
from hwangmod.farm.job import JobSpec, load_job
from hwangmod.farm.shards import shard_scenes
from hwangmod.scene.draws import stream_rng
from hwangmod.sensor import effects

TMP_PREFIX = ".tmp-"
RUNNING_DIR = "running"


@dataclass
class RenderSummary:
    out: str
    split: str
    scenes_total: int
    scenes_done: int = 0
    scenes_skipped: int = 0
    scenes_failed: int = 0
    scenes_elsewhere: int = 0  # claimed by another live process sharing the folder
    images: int = 0
    seconds: float = 0.0
    finalized: bool = False
    peak_rss_mib: float = 0.0  # the largest resident memory of one render process (this one, or a worker)
    device: str = ""  # the renderer's device (Cycles: "CPU", "OPTIX (NVIDIA H100 ...)", ...)
    stages: dict = field(default_factory=lambda: defaultdict(float))

    def line(self) -> str:
        rate = self.images / self.seconds if self.seconds > 0 else 0.0
        s = (f"rendered {self.scenes_done} scenes ({self.images} images) in {self.seconds:.1f} s "
             f"({rate * 3600:.0f} images/h{', on ' + self.device if self.device else ''}), "
             f"skipped {self.scenes_skipped} complete")
        if self.scenes_elsewhere:
            s += f", {self.scenes_elsewhere} in progress in another process"
        if self.peak_rss_mib:
            s += f", peak memory {self.peak_rss_mib:.0f} MiB per process"
        if self.scenes_failed:
            s += f", {self.scenes_failed} FAILED (hwangmod jobs status shows why)"
        return s + f" -> {self.out}/{self.split}" + ("" if self.finalized else " (not finalized: scenes remain)")


def marker_path(root, split: str, pid: int | None = None, host: str | None = None) -> Path:
    """The progress marker of process ``pid`` (default: this one) on ``host`` (default: this machine)."""
    host = socket.gethostname() if host is None else host
    return state_dir(root, split) / RUNNING_DIR / f"{host}-{os.getpid() if pid is None else pid}.json"


def read_marker(path) -> dict | None:
    """{"scene", "stage", "view", "host", "pid", "time"} of a progress marker, None if absent or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


class ProgressMarker:
    """Writes this process's progress marker (see the module docstring); ``close()`` removes it."""

    def __init__(self, root, split: str):
        self.path, self.root, self.split = marker_path(root, split), root, split
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def set(self, scene: int, stage: str, view: int | None = None) -> None:
        bk.refresh_claim(self.root, self.split, scene)
        rec = {"scene": scene, "stage": stage, "view": view, "host": socket.gethostname(), "pid": os.getpid(),
               "time": time.time()}
        write_text_atomic(self.path, json.dumps(rec))

    def close(self) -> None:
        self.path.unlink(missing_ok=True)


def clean_stale_markers(root, split: str) -> int:
    """Remove progress markers that processes of this host, now dead, left behind."""
    d = state_dir(root, split) / RUNNING_DIR
    host, n = socket.gethostname(), 0
    for p in d.glob("*.json") if d.is_dir() else []:
        rec = read_marker(p)
        if rec is None or rec.get("host") != host or rec.get("pid") == os.getpid():
            continue
        try:
            os.kill(int(rec["pid"]), 0)
        except ProcessLookupError:
            p.unlink(missing_ok=True)
            n += 1
        except (OSError, ValueError, TypeError):
            continue  # alive under another user, or not a pid: leave it
    return n


def clean_stale_tmp(split_dir: Path, scenes=None) -> int:
    """Remove temporary scene folders left by killed runs (only those of ``scenes`` when given)."""
    own = None if scenes is None else {layout.scene_name(k) for k in scenes}
    n = 0
    if split_dir.is_dir():
        for d in split_dir.iterdir():
            if d.name.startswith(TMP_PREFIX) and d.is_dir():
                if own is None or d.name[len(TMP_PREFIX):len(TMP_PREFIX) + 6] in own:
                    shutil.rmtree(d, ignore_errors=True)
                    n += 1
    return n


def _check_writable(out: Path):
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise HwangmodError(f"output folder is not writable ({exc.strerror})", out) from None


def job_classes(spec: JobSpec) -> ClassMap:
    """The job's class map: ``<models>/classes.json`` checked against its models (absent: obj 1
    ripe, obj 2 unripe), limited to the preset's ``[fruit] classes``. A map naming a model that does not
    exist, or an unknown class, is a FormatError naming the file (exit 2)."""
    models = Path(spec.job["models"])
    info = models / layout.MODELS_INFO
    obj_ids = sorted(jsonio.load_models_info(info)) if info.exists() else None
    cm = load_classes(models, obj_ids)
    wanted = set(spec.preset["fruit"]["classes"])
    keep = [o for o in cm if cm[o] in wanted]
    missing = sorted(wanted - {cm[o] for o in keep})
    if missing:
        raise SpecError(f"class {missing[0]!r} has no model in {models}", spec.path, "fruit.classes")
    return cm.restrict(keep)


def job_obj_ids(spec: JobSpec) -> ClassMap:
    """The obj_ids the job renders, as a ClassMap (iterates like the sorted obj_id list)."""
    return job_classes(spec)


def complete_scenes(spec: JobSpec) -> set[int]:
    split_dir = spec.out / spec.job["split"]
    if not split_dir.is_dir():
        return set()
    names = {d.name for d in split_dir.iterdir() if layout.SCENE_DIR_RE.match(d.name)}
    return {k for k in range(spec.job["scenes"]) if layout.scene_name(k) in names}


def render_job(job, out=None, scenes=None, seed=None, progress=True, scene_indices=None, renderer=None,
               finalize="auto", shard=None, max_scenes=None, force=False) -> RenderSummary:
    """Render (the remaining scenes of) a job.

    ``shard=(I, N)`` renders scenes k with k mod N == I; ``scene_indices`` an explicit subset;
    ``max_scenes`` stops after that many newly rendered scenes (the local executor restarts processes so).
    ``finalize``: True always rebuilds the split files, False never, "auto" when every scene of the job is
    complete. A scene that fails is recorded (``hwangmod jobs status``) and the shard goes on.
    A complete scene made with another job (seed, preset, settings, versions: ``bookkeeping.made_with``) is
    a HwangmodError naming the difference, nothing changed; ``force`` renders those scenes again.
    SIGINT / SIGTERM end the process (one line, exit 130 / 143), the scene in progress abandoned.
    """
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.sampler import sample_scene

    spec: JobSpec = job if isinstance(job, JobSpec) else load_job(job, out=out, scenes=scenes, seed=seed)
    j = spec.job
    root, split = Path(j["output"]), j["split"]
    obj_ids = job_obj_ids(spec)
    assets = load_assets(j["models"], j["occluders"], obj_ids, j["models_eval"], spec.path)
    _check_writable(root)
    split_dir = root / split
    split_dir.mkdir(parents=True, exist_ok=True)
    indices = shard_scenes(j["scenes"], shard) if scene_indices is None else list(scene_indices)
    clean_stale_tmp(split_dir, indices)
    clean_stale_markers(root, split)
    done = complete_scenes(spec) & set(indices)
    redo = set(bk.check_complete(spec, done, force))
    todo = [k for k in indices if k not in done or k in redo]
    summ = RenderSummary(str(root), split, len(indices), scenes_skipped=len(done - redo))
    t_start = time.perf_counter()
    if todo:
        if renderer is None:
            renderer = make_renderer(spec.render)
        bar = _progress(len(todo) * j["views"], progress)
        marker = ProgressMarker(root, split)
        where = {"scene": None}
        message = lambda: (f"interrupted{' in scene ' + str(where['scene']) if where['scene'] is not None else ''}; "
                           f"{len(complete_scenes(spec))} complete scenes kept: run the same command again to resume")
        try:
            with bk.exit_on_signal(message):
                for k in todo:
                    if max_scenes is not None and summ.scenes_done >= max_scenes:
                        break
                    if k not in redo and (split_dir / layout.scene_name(k)).is_dir():
                        summ.scenes_skipped += 1  # another process finished it meanwhile
                        continue
                    if not bk.claim_scene(root, split, k):
                        summ.scenes_elsewhere += 1
                        continue
                    where["scene"], t0 = k, time.time()
                    try:
                        _render_scene(k, spec, assets, renderer, split_dir, summ, sample_scene, marker, k in redo)
                    except (KeyboardInterrupt, HwangmodError):
                        raise
                    except Exception as exc:  # a scene-level crash: record it, go on with the shard
                        _record_failure(root, split, k, exc)
                        summ.scenes_failed += 1
                        continue
                    finally:
                        bk.release_claim(root, split, k)
                    summ.device = summ.device or getattr(renderer, "device", "")
                    _record_done(root, split, k, t0, j["views"], shard)
                    marker.set(k, "done")
                    summ.images += j["views"]
                    summ.scenes_done += 1
                    bar.update(j["views"])
        finally:
            marker.close()
        bar.close()
    if finalize is True or (finalize == "auto" and len(complete_scenes(spec)) == j["scenes"]):
        t = time.perf_counter()
        _finalize(spec, obj_ids)
        summ.finalized = True
        summ.stages["finalize"] += time.perf_counter() - t
    summ.seconds = time.perf_counter() - t_start
    summ.peak_rss_mib = peak_rss_mib("self")
    return summ


def peak_rss_mib(who: str = "self") -> float:
    """Peak resident memory (MiB) of this process (``self``) or of the largest finished child (``children``)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF if who == "self" else resource.RUSAGE_CHILDREN)
    return r.ru_maxrss / 1024.0  # Linux reports KiB


def finalize_job(job, out=None, scenes=None, seed=None) -> RenderSummary:
    """``hwangmod render --finalize``: rebuild camera.json, models, summaries and targets from the scenes."""
    spec = job if isinstance(job, JobSpec) else load_job(job, out=out, scenes=scenes, seed=seed)
    if not (spec.out / spec.job["split"]).is_dir():
        raise HwangmodError("nothing rendered yet", spec.out / spec.job["split"])
    _finalize(spec, job_obj_ids(spec))
    n = len(complete_scenes(spec))
    return RenderSummary(str(spec.out), spec.job["split"], spec.job["scenes"], scenes_skipped=n, finalized=True)


def _finalize(spec: JobSpec, obj_ids) -> dict:
    r = spec.render
    return finalize_split(spec.out, spec.job["split"], obj_ids, r["width"], r["height"], spec.K(), r["depth_scale"],
                          dict(zip(layout.MODEL_KINDS, (spec.job["models"], spec.job["models_eval"]))),
                          spec.annotate["min_visib_fract"])


def _record_done(root, split, k, t0, views, shard):
    d = state_dir(root, split)
    (d / "done").mkdir(parents=True, exist_ok=True)
    rec = {"scene": k, "images": views, "started": t0, "finished": time.time(), "host": socket.gethostname(),
           "pid": os.getpid(), "shard": list(shard) if shard else None}
    write_text_atomic(d / "done" / f"{k:06d}.json", json.dumps(rec))
    (d / "failed" / f"{k:06d}.txt").unlink(missing_ok=True)


def _record_failure(root, split, k, exc):
    d = state_dir(root, split) / "failed"
    d.mkdir(parents=True, exist_ok=True)
    frame = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    where = f" ({Path(frame.filename).name}:{frame.lineno})" if frame else ""
    line = f"{type(exc).__name__}: {exc}{where}".replace("\n", " ")
    write_text_atomic(d / f"{k:06d}.txt", line + "\n")
    print(f"hwangmod: scene {k} failed: {line}", file=sys.stderr)


def make_renderer(render_cfg: dict):
    """The job's render engine: Cycles through bpy (default) or the bpy-free rasteriser."""
    if render_cfg.get("engine", "cycles") == "raster":
        from hwangmod.render.raster_engine import RasterEngine

        return RasterEngine(render_cfg)
    from hwangmod.render.blender import BlenderRenderer

    return BlenderRenderer(render_cfg)


def _render_scene(k, spec, assets, renderer, split_dir: Path, summ, sample_scene, marker, replace=False):
    marker.set(k, "sample")
    t = time.perf_counter()
    scene = sample_scene(spec.preset, spec.sampling(), assets, k)
    summ.stages["sample"] += time.perf_counter() - t
    marker.set(k, "build")
    t = time.perf_counter()
    renderer.build(scene, assets)
    summ.stages["build"] += time.perf_counter() - t
    fx_rng = stream_rng(spec.job["seed"], k, "camera_effects") if effects.enabled(spec.effects) else None
    passes = []
    for i, view in enumerate(scene["views"]):
        marker.set(k, "render", i)
        t, label_s = time.perf_counter(), getattr(renderer, "label_seconds", 0.0)
        p = renderer.render_view(view)
        label_s = getattr(renderer, "label_seconds", 0.0) - label_s  # Cycles' label render, its own stage
        summ.stages["render"] += time.perf_counter() - t - label_s
        summ.stages["label pass"] += label_s
        if spec.depth_noise["enabled"]:
            from hwangmod.sensor.depth_noise import realsense_d435

            dn = {k2: v for k2, v in spec.depth_noise.items() if k2 != "enabled"}
            p["depth_noisy_mm"] = realsense_d435(p["depth_mm"], spec.camera["fx"],
                                                 np.random.default_rng(view["cycles_seed"]), **dn)
        if fx_rng is not None:
            t = time.perf_counter()
            _apply_camera_effects(spec.effects, fx_rng, scene, i, p)
            summ.stages["effects"] += time.perf_counter() - t
        p.pop("rgb_linear", None)  # 3.7 MB a 640x480 view: not kept for the whole scene
        passes.append(p)
    marker.set(k, "write")
    t = time.perf_counter()
    tmp = split_dir / f"{TMP_PREFIX}{layout.scene_name(k)}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        _write_scene(tmp, spec, scene, passes, assets)
        dest = split_dir / layout.scene_name(k)
        if replace and dest.is_dir():  # --force over a scene of another job: swap, then drop the old one
            old = split_dir / f"{TMP_PREFIX}{layout.scene_name(k)}-{os.getpid()}-old"
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
            tmp = None
        try:
            if tmp is not None:
                os.replace(tmp, dest)
        except OSError:
            if not (split_dir / layout.scene_name(k)).is_dir():
                raise
            shutil.rmtree(tmp)  # another process finished the same scene first (identical content)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    summ.stages["annotate+write"] += time.perf_counter() - t


def _apply_camera_effects(cfg: dict, rng, scene: dict, i: int, p: dict) -> None:
    """Draw view i's effect parameters (recorded in ``scene["views"][i]["effects"]``), replace the pass's
    rgb by the processed image and set its JPEG quality. Labels (depth, index) are left as they are."""
    from hwangmod.render.exr import linear_to_srgb8, srgb8_to_linear

    views = scene["views"]
    params = effects.sample_effects(cfg, rng, sequence=bool(scene.get("sequence")))
    motion = effects.frame_motion(views, i) if "shutter" in params else None
    rgb_linear = p["rgb_linear"] if "rgb_linear" in p else srgb8_to_linear(p["rgb"])  # a renderer without it
    lin = effects.apply_effects(rgb_linear, p["depth_mm"], params, scene["image"]["K"], motion)
    p["rgb"] = linear_to_srgb8(lin)
    p["jpeg_quality"] = params.get("jpeg_quality")
    views[i]["effects"] = params


def fruit_poses(fruits, view) -> list[tuple]:
    """[(obj_id, R_m2c, t_m2c)] of a SceneSpec's fruit in a view's camera frame (mm)."""
    return [(f["obj_id"], *model_to_camera(view["R_w2c"], view["t_w2c"], f["R"], f["t"])) for f in fruits]


def annotate_views(scene: dict, passes: list[dict], models: dict, annotate_cfg: dict) -> list[View]:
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


def _write_scene(tmp: Path, spec: JobSpec, scene: dict, passes: list[dict], assets) -> None:
    """Annotate and write one scene folder, its SceneSpec and (for a sequence) its track ids."""
    from hwangmod.scene.spec import save_spec

    j = spec.job
    views = annotate_views(scene, passes, {o: s.mesh for o, s in assets.models.items()}, spec.annotate)
    for v, p in zip(views, passes):  # the job's JPEG quality, or the camera effects' per-image one
        v.jpeg_quality = p.get("jpeg_quality") or spec.render["jpeg_quality"]
    write_scene(tmp, j["split"], j["dataset"], scene["image"]["K"], spec.render["depth_scale"], views,
                job_classes(spec).restrict(assets.models), spec.annotate["min_visib_fract"])
    sl = layout.SceneLayout(tmp, j["split"])
    save_spec(sl.scene_spec, {**scene, bk.MADE_WITH: bk.made_with(spec)})
    if scene.get("sequence"):
        save_scene_tracks(sl, scene["sequence"]["trajectory"], range(len(views)), [f["obj_id"] for f in scene["fruits"]])


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, enabled):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="img", desc="render", file=sys.stderr, dynamic_ncols=True)
