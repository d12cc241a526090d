"""Render a job: the loop over its scenes (shard, resume, claims, records, finalize) and its summary.

Each scene goes through :func:`hwangmod.farm.pipeline.render_scene` (sample -> build -> render views ->
depth noise, camera effects -> annotate -> write -> rename); what a run leaves beside the dataset (progress
markers, done / failed records, claims, the job record, which scenes are complete) is
:mod:`hwangmod.farm.bookkeeping`'s, shared with ``hwangmod jobs status``; the engine comes from
:func:`hwangmod.render.create_engine` (:class:`hwangmod.scene.spec.Engine`).

Mapping: job scene k is BOP scene folder ``<split>/<k:06d>`` with image ids 0..views-1 (one job scene per
folder, so a folder never exceeds 1000 images and shards never share a folder). A scene is written into
``<split>/.tmp-<k:06d>-<pid>/`` and renamed into place when complete; it is complete exactly when its
folder exists. A run skips complete scenes and removes stale temporary folders of *its own* scenes, so a
killed run (kill -9 at any moment) resumes where it stopped, and shards of one job can share an output
folder. Book-keeping lives in ``<out>/.hwangmod/<split>/``, never inside scene folders, so it cannot break
determinism.
"""

from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from hwangmod.bop import layout
from hwangmod.bop.writer import finalize_split
from hwangmod.core.errors import HwangmodError
from hwangmod.farm import bookkeeping as bk
from hwangmod.farm.job import JobSpec, load_job
from hwangmod.farm.pipeline import StageClock, render_scene
from hwangmod.farm.shards import shard_scenes
from hwangmod.render import create_engine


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
    stages: dict = field(default_factory=lambda: defaultdict(float))  # wall s per stage (pipeline.StageClock)
    stages_cpu: dict = field(default_factory=lambda: defaultdict(float))  # this process's CPU s per stage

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


def _check_writable(out: Path):
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise HwangmodError(f"output folder is not writable ({exc.strerror})", out) from None


def job_obj_ids(spec: JobSpec):
    """The job's ClassMap: :meth:`JobSpec.classes` (kept for callers of the earlier name)."""
    return spec.classes()


def render_job(job, out=None, scenes=None, seed=None, progress=True, scene_indices=None, renderer=None,
               finalize="auto", shard=None, max_scenes=None, force=False, on_scene_done=None) -> RenderSummary:
    """Render (the remaining scenes of) a job.

    ``shard=(I, N)`` renders scenes k with k mod N == I; ``scene_indices`` an explicit subset;
    ``max_scenes`` stops after that many newly rendered scenes (the local executor restarts processes so).
    ``renderer``: an :class:`hwangmod.scene.spec.Engine` to use (the caller's, not closed here); default
    the job's, :func:`hwangmod.render.create_engine`, closed at the end. ``on_scene_done(k, summary)`` is
    called after each newly completed scene (benchmarks sample memory there).
    ``finalize``: True always rebuilds the split files, False never, "auto" when every scene of the job is
    complete. A scene that fails is recorded (``hwangmod jobs status``) and the shard goes on.
    A complete scene made with another job (seed, preset, settings, versions: ``bookkeeping.made_with``) is
    a HwangmodError naming the difference, nothing changed; ``force`` renders those scenes again.
    SIGINT / SIGTERM end the process (one line, exit 130 / 143), the scene in progress abandoned.
    """
    spec: JobSpec = job if isinstance(job, JobSpec) else load_job(job, out=out, scenes=scenes, seed=seed)
    j = spec.job
    root, split = Path(j["output"]), j["split"]
    classes = spec.classes()
    assets = spec.assets(classes)
    _check_writable(root)
    split_dir = root / split
    split_dir.mkdir(parents=True, exist_ok=True)
    indices = shard_scenes(j["scenes"], shard) if scene_indices is None else list(scene_indices)
    bk.clean_stale_tmp(split_dir, indices)
    bk.clean_stale_markers(root, split)
    done = bk.complete_scenes(spec) & set(indices)
    redo = set(bk.check_complete(spec, done, force))
    todo = [k for k in indices if k not in done or k in redo]
    summ = RenderSummary(str(root), split, len(indices), scenes_skipped=len(done - redo))
    clock = StageClock(summ.stages, summ.stages_cpu)
    t_start = time.perf_counter()
    if todo:
        bk.write_job_record(spec)  # what merge needs to finalise this folder's scenes elsewhere
        engine = renderer if renderer is not None else create_engine(spec.render)
        bar = _progress(len(todo) * j["views"], progress)
        hooked = progress and hasattr(engine, "on_progress")  # progress within an image (Cycles: samples)
        if hooked:
            engine.on_progress = bar.within
        marker = bk.ProgressMarker(root, split)
        where = {"scene": None}
        message = lambda: (f"interrupted{' in scene ' + str(where['scene']) if where['scene'] is not None else ''}; "
                           f"{len(bk.complete_scenes(spec))} complete scenes kept: run the same command again to resume")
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
                        render_scene(k, spec, assets, engine, split_dir, classes, clock, marker, k in redo)
                    except (KeyboardInterrupt, HwangmodError):
                        raise
                    except Exception as exc:  # a scene-level crash: record it, go on with the shard
                        bk.record_failure(root, split, k, exc)
                        summ.scenes_failed += 1
                        continue
                    finally:
                        bk.release_claim(root, split, k)
                    summ.device = summ.device or engine.device
                    bk.record_done(root, split, k, t0, j["views"], shard)
                    marker.set(k, "done")
                    summ.images += j["views"]
                    summ.scenes_done += 1
                    bar.update(j["views"])
                    if on_scene_done is not None:
                        on_scene_done(k, summ)
        finally:
            marker.close()
            if hooked:
                engine.on_progress = None
            if renderer is None:
                engine.close()
        bar.close()
    if finalize is True or (finalize == "auto" and len(bk.complete_scenes(spec)) == j["scenes"]):
        with clock("finalize"):
            _finalize(spec)
        summ.finalized = True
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
    _finalize(spec)
    n = len(bk.complete_scenes(spec))
    return RenderSummary(str(spec.out), spec.job["split"], spec.job["scenes"], scenes_skipped=n, finalized=True)


def _finalize(spec: JobSpec) -> dict:
    return finalize_split(spec.out, spec.job["split"], **bk.finalize_inputs(spec))


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


class ImageBar:
    """The render progress bar, in images: whole images done (``update(n)``: the runner, per scene) plus
    the share of the scene's image in progress that the engine reports (``within(view, done, total,
    status)``: Cycles' samples, see :func:`hwangmod.render.blender._render_stats`), so it moves during a
    long render and shows Cycles' status ("view 1: Sample 17/64", "view 0: Updating Scene BVH")."""

    FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total_fmt} img [{elapsed}<{remaining}{postfix}]"

    def __init__(self, total, file=None):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="img", desc="render", file=file or sys.stderr, dynamic_ncols=True,
                        bar_format=self.FORMAT)
        self.done = 0  # whole images of finished scenes

    def _to(self, n: float) -> None:
        n = min(float(n), float(self.bar.total))
        if n != self.bar.n:
            self.bar.update(n - self.bar.n)

    def update(self, n: int) -> None:
        self.done += n
        self._to(self.done)
        self.bar.set_postfix_str("")

    def within(self, view: int, done: int, total: int, status: str) -> None:
        self._to(self.done + view + (done / total if total > 0 else 0.0))
        self.bar.set_postfix_str(f"view {view}: {status}")

    def close(self) -> None:
        self.bar.close()


def _progress(total, enabled):
    return ImageBar(total) if enabled else _NoBar()
