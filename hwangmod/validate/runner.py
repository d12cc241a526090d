"""The validate entry point: :func:`validate_dataset` runs the dataset-level checks, then
:func:`check_scene` on every scene (in ``workers`` forked processes), then the split-level checks.

Scenes are checked independently; only JSON-derived numbers (obj_id, visib_fract per instance) are kept
across scenes, so memory does not grow with the dataset.
"""

from __future__ import annotations

import random
import sys
import time
from pathlib import Path

from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import load_min_visib_fract, load_scene
from hwangmod.errors import FormatError, HwangmodError
from hwangmod.validate import coco, files, pixels, scene_json, split
from hwangmod.validate.context import RunContext, SceneContext, SceneResult
from hwangmod.validate.models import check_models
from hwangmod.validate.report import Report, Sink


def check_scene(sl: layout.SceneLayout, ctx: RunContext) -> SceneResult:
    """Every check of one scene folder; findings come back in the result (nothing is raised)."""
    sink = Sink(ctx.root)
    try:
        data = load_scene(sl, check_rotation=False)
    except FormatError as exc:
        sink.format_error(exc)
        return SceneResult(sink.items, 0, 0, 0, {}, False)
    sc = SceneContext(ctx, sl, data, sink)
    sc.im_ids = scene_json.check_json_ids(sc)
    scene_json.check_geometry(sc)
    complete = files.check_files(sc)
    coco_doc = coco.load_coco(sc)
    check_ids = sorted(complete)
    if ctx.sample is not None and len(check_ids) > ctx.sample:
        check_ids = sorted(random.Random(sl.scene_id).sample(check_ids, ctx.sample))
    coco_anns = coco.coco_by_image(sc, coco_doc) if coco_doc is not None else None
    n_inst = 0
    for im_id in check_ids:
        n, visible = pixels.check_image(sc, im_id)
        n_inst += n
        if coco_anns is not None and visible is not None:
            coco.check_coco_image(sc, im_id, coco_anns.get(im_id, []), visible)
    if coco_doc is not None:
        coco.check_coco_images(sc, coco_doc)
    split.check_valid_poses(sc)
    visib = {i: [(g["obj_id"], gi["visib_fract"]) for g, gi in zip(sc.gt[i], sc.info[i])] for i in sc.im_ids}
    return SceneResult(sink.items, len(sc.gt), len(check_ids), n_inst, visib, True)


_CTX: RunContext | None = None  # the worker's context (set once per process)


def _init_worker(ctx: RunContext) -> None:
    global _CTX
    _CTX = ctx


def _scene_task(args):
    split_name, sid = args
    return split_name, sid, check_scene(layout.DatasetLayout(_CTX.root).scene(split_name, sid), _CTX)


def _map(tasks, ctx: RunContext, workers: int, progress: bool):
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="scene", desc="validate", file=sys.stderr, dynamic_ncols=True)
    if workers <= 1 or len(tasks) <= 1:
        _init_worker(ctx)
        for t in tasks:
            yield _scene_task(t)
            bar and bar.update(1)
    else:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(workers, initializer=_init_worker, initargs=(ctx,)) as pool:
            for r in pool.imap(_scene_task, tasks, chunksize=max(1, min(16, len(tasks) // (4 * workers)))):
                yield r
                bar and bar.update(1)
    bar and bar.close()


def validate_dataset(root, splits=None, workers: int = 1, sample: int | None = None, depth_tol: float = 2.0,
                     progress: bool = False) -> Report:
    """Check a BOP dataset (``splits`` default: all; ``sample`` images per scene; ``depth_tol`` in mm);
    raises HwangmodError only when it cannot run (no such folder, no such split, a bad option)."""
    root = Path(root)
    t0 = time.perf_counter()
    dl = layout.DatasetLayout(root)
    splits = dl.select_splits(splits)
    if sample is not None and sample < 1:
        raise HwangmodError("--sample must be at least 1")
    sink = Sink(root)
    camera = None
    try:
        camera = jsonio.load_camera(dl.camera)
    except FormatError as exc:
        sink.format_error(exc)
    infos, models = check_models(root, sink)
    report = Report(str(root), list(splits))
    for split_name in splits:
        ctx = RunContext(root, camera, sorted(infos), models, sample, depth_tol, load_min_visib_fract(dl, split_name))
        visib = {}
        for _, sid, res in _map([(split_name, sid) for sid in dl.scene_ids(split_name)], ctx, workers, progress):
            sink.items.extend(res.findings)
            report.scenes += 1
            report.images += res.images
            report.images_checked += res.images_checked
            report.instances_checked += res.instances_checked
            if res.ok:
                visib[sid] = res.visib
        split.check_split_level(root, split_name, visib, ctx, sink)
        if split_name.startswith("test"):
            split.check_targets(root, split_name, visib, sink)
    report.findings = sorted(set(sink.items))
    report.seconds = time.perf_counter() - t0
    return report
