"""The validate entry point: :func:`validate_dataset` runs the dataset-level checks, then
:func:`check_scene` on every scene (in ``workers`` forked processes), then the split-level checks.

Scenes are checked independently; only JSON-derived numbers (obj_id, visib_fract per instance, the
distinct cam_K) are kept across scenes, so memory does not grow with the dataset.

Image integrity: every checked image's rgb file must end as a complete PNG / JPEG (cheap); the files of
``decode_sample`` images per split (spread over the scenes, seeded, so repeatable) are fully decoded and
verified (:mod:`hwangmod.validate.files`); ``deep`` decodes every image.
"""

from __future__ import annotations

import random
import sys
import time
from pathlib import Path

from hwangmod.bop import jsonio, layout
from hwangmod.bop.dataset import load_min_visib_fract, load_scene
from hwangmod.bop.provenance import dataset_by_hwangmod, scene_made_with, versions_differ
from hwangmod.core.errors import FormatError, HwangmodError
from hwangmod.validate import coco, files, notes, pixels, scene_json, split
from hwangmod.validate.context import RunContext, SceneContext, SceneResult
from hwangmod.validate.models import check_models
from hwangmod.validate.report import DECODE_SAMPLE, WARNING, Report, Sink, merge_tallies, short

ALL = -1  # decode plan value: every image of the scene


def decode_plan(scene_ids: list[int], n: int, seed: int = 0) -> dict[int, int]:
    """{scene_id: images to fully decode}: ``n`` images spread over the scenes as evenly as possible
    (``n // scenes`` each, the remainder to scenes drawn with ``random.Random(seed)``); ``n < 0``: all."""
    if n < 0:
        return {s: ALL for s in scene_ids}
    if not scene_ids or n == 0:
        return {}
    base, extra = divmod(n, len(scene_ids))
    lucky = set(random.Random(seed).sample(scene_ids, extra))
    return {s: base + (s in lucky) for s in scene_ids if base + (s in lucky) > 0}


def check_scene(sl: layout.SceneLayout, ctx: RunContext, decode: int = 0) -> SceneResult:
    """Every check of one scene folder (``decode`` images fully decoded, :data:`ALL` for every one);
    findings come back in the result (nothing is raised)."""
    return _check_scene(sl, ctx, decode)[0]


def _check_scene(sl: layout.SceneLayout, ctx: RunContext, decode: int) -> tuple[SceneResult, dict, int]:
    """:func:`check_scene`, the scene's {cam_K tuple: images} for the split-level camera check and the
    number of images fully decoded."""
    sink = Sink(ctx.root)
    try:  # scene_gt_info is optional in another tool's dataset (BlenderProc without calc_mask_info_coco)
        data = load_scene(sl, gt_info=ctx.exact or sl.scene_gt_info.exists(), check_rotation=False)
    except FormatError as exc:
        sink.format_error(exc)
        return SceneResult(sink.items, 0, 0, 0, {}, False), {}, 0
    sc = SceneContext(ctx, sl, data, sink)
    sc.im_ids = scene_json.check_json_ids(sc)
    scene_json.check_geometry(sc)
    complete = files.check_files(sc)
    if sc.info is None:
        sink.tally("absent_gt_info")
    if not sc.has_depth:
        sink.tally("absent_depth")
    if not sc.has_masks:
        sink.tally("absent_masks")
    coco_doc = coco.load_coco(sc)
    check_ids = sorted(complete)
    if ctx.sample is not None and len(check_ids) > ctx.sample:
        check_ids = sorted(random.Random(sl.scene_id).sample(check_ids, ctx.sample))
    coco_anns = coco.coco_by_image(sc, coco_doc) if coco_doc is not None else None
    decode_ids = sorted(complete)
    if decode != ALL and len(decode_ids) > decode:
        decode_ids = random.Random(sl.scene_id + 1).sample(decode_ids, decode)
    n_inst = 0
    for im_id in check_ids:
        files.check_rgb_tail(sc, im_id)
        n, visible = pixels.check_image(sc, im_id)
        n_inst += n
        if coco_anns is not None and visible is not None:
            coco.check_coco_image(sc, im_id, coco_anns.get(im_id, []), visible)
    for im_id in sorted(decode_ids):  # after the pixel checks: a file they found unreadable is listed once
        files.check_decode(sc, im_id)
    if coco_doc is not None:
        coco.check_coco_images(sc, coco_doc)
    split.check_valid_poses(sc)
    visib = {} if sc.info is None else {i: [(g["obj_id"], gi["visib_fract"]) for g, gi in zip(sc.gt[i], sc.info[i])]
                                        for i in sc.im_ids}
    res = SceneResult(sink.items, len(sc.gt), len(check_ids), n_inst, visib, sc.info is not None, sink.tallies,
                      scene_made_with(sl) if ctx.exact else None)
    return res, scene_json.camera_matrices(sc), len(decode_ids)


_CTX: RunContext | None = None  # the worker's context (set once per process)


def _init_worker(ctx: RunContext) -> None:
    global _CTX
    _CTX = ctx


def _scene_task(args):
    split_name, sid, decode = args
    return split_name, sid, _check_scene(layout.DatasetLayout(_CTX.root).scene(split_name, sid), _CTX, decode)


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

        from hwangmod.validate import zbuffer

        zbuffer.load()  # built here, inherited by the forked workers (their exit skips atexit: no leftovers)
        with mp.get_context("fork").Pool(workers, initializer=_init_worker, initargs=(ctx,)) as pool:
            for r in pool.imap(_scene_task, tasks, chunksize=max(1, min(16, len(tasks) // (4 * workers)))):
                yield r
                bar and bar.update(1)
    bar and bar.close()


def _merge_camera_warning(findings: list, split_name: str, camera, cams: dict, sink: Sink, exact: bool = True) -> list:
    """When the whole split used one cam_K that camera.json disagrees with: one warning on camera.json
    stating both, instead of the same per-image warning on every image of the split. In another tool's
    dataset with several cameras (per-image cam_K, which BOP allows): one note instead of the warnings."""
    def per_image(f):
        return f.severity == WARNING and f.message.endswith(scene_json.CAM_K_DIFFERS)

    msg = scene_json.camera_json_disagrees(camera, cams)
    if msg is None:
        n = sum(map(per_image, findings))
        if exact or not n or len(cams) < 2:
            return findings
        sink.note(layout.DatasetLayout(sink.root).camera, f"split {split_name}: {sum(cams.values())} images use "
                  f"{len(cams)} different cam_K, {n} of them not {layout.CAMERA_JSON}'s (per-image intrinsics, as "
                  f"BOP's {layout.SCENE_CAMERA} allows; each image is checked with its own)")
        return [f for f in findings if not per_image(f)]
    sink.warning(layout.DatasetLayout(sink.root).camera, f"split {split_name}: {msg}")
    return [f for f in findings if not per_image(f)]


def _classes(root, infos, sink: Sink, exact: bool):
    """The dataset's class map (classes.json checked against models_info; a bad file is an error and the
    default names are used). In another tool's dataset an obj_id that classes.json leaves out is a class
    of its own (a warning says so)."""
    from hwangmod.bop.dataset import classes_for, unmapped_obj_ids
    from hwangmod.core.classes import as_class_map

    try:
        cm = classes_for(root, sorted(infos), exact)
        if not exact:
            left = unmapped_obj_ids(root, sorted(infos))
            if left:
                sink.warning(layout.DatasetLayout(root).classes, f"obj_ids {short(left)} have no class here: each is "
                             f"a class of its own ({cm.name(left[0])}, ...) in stats, eval and export")
        return cm
    except FormatError as exc:
        sink.format_error(exc)
        return as_class_map(sorted(infos))


def _versions_warning(made: list, sink: Sink) -> None:
    """One warning when the scenes were made with different library versions (their made_with records):
    the packages with every version seen, and the first scene that differs from the first one."""
    differ = versions_differ(m for _, m in made)
    if not differ:
        return
    first = (made[0][1].get("versions") or {})
    odd = [d for d, m in made if any((m.get("versions") or {}).get(k) != first.get(k) for k in differ)]
    pkgs = "; ".join(f"{k} {', '.join(v)}" for k, v in sorted(differ.items()))
    sink.warning(odd[0], f"the scenes were made with different library versions ({pkgs}): {len(odd)} of "
                         f"{len(made)} scenes differ from {sink.rel(made[0][0])} (their bytes may differ from a "
                         "re-render; render --force re-renders them)")


def validate_dataset(root, splits=None, workers: int = 1, sample: int | None = None, depth_tol: float = 2.0,
                     progress: bool = False, deep: bool = False, decode_sample: int = DECODE_SAMPLE) -> Report:
    """Check a BOP dataset (``splits`` default: all; ``sample`` images per scene; ``depth_tol`` in mm;
    ``decode_sample`` images per split fully decoded, every image with ``deep``); raises HwangmodError
    only when it cannot run (no such folder, no such split, a bad option)."""
    root = Path(root)
    t0 = time.perf_counter()
    dl = layout.DatasetLayout(root)
    splits = dl.select_splits(splits)
    if sample is not None and sample < 1:
        raise HwangmodError("--sample must be at least 1")
    if decode_sample < 0:
        raise HwangmodError("--decode-sample must be at least 0")
    sink = Sink(root)
    camera = None
    try:
        camera = jsonio.load_camera(dl.camera)
    except FormatError as exc:
        sink.format_error(exc)
    exact = dataset_by_hwangmod(root)
    infos, models = check_models(root, sink, exact)
    notes.dataset_notes(root, exact, sink)
    split.check_root_files(root, sink)
    report = Report(str(root), list(splits))
    classes = _classes(root, infos, sink, exact)
    made = []  # (scene folder, made_with) of every scene checked
    for split_name in splits:
        ctx = RunContext(root, camera, classes, models, sample, depth_tol, load_min_visib_fract(dl, split_name),
                         exact)
        visib, cams, found, tallies, no_info = {}, {}, [], {}, set()
        sids = dl.scene_ids(split_name)
        plan = decode_plan(sids, -1 if deep else decode_sample)
        for _, sid, (res, k, n_dec) in _map([(split_name, s, plan.get(s, 0)) for s in sids], ctx, workers, progress):
            found.extend(res.findings)
            for key, n in k.items():
                cams[key] = cams.get(key, 0) + n
            report.scenes += 1
            report.images += res.images
            report.images_checked += res.images_checked
            report.images_decoded += n_dec
            report.instances_checked += res.instances_checked
            if res.ok:
                visib[sid] = res.visib
            elif "absent_gt_info" in res.tallies:
                no_info.add(sid)
            merge_tallies(tallies, res.tallies)
            if res.made_with is not None:
                made.append((dl.scene(split_name, sid).dir, res.made_with))
        sink.items.extend(_merge_camera_warning(found, split_name, camera, cams, sink, exact))
        notes.split_notes(root, split_name, tallies, visib, exact, sink)
        split.check_split_level(root, split_name, visib, ctx, sink)
        if split_name.startswith("test"):
            split.check_targets(root, split_name, visib, sink, skip=no_info)
    _versions_warning(made, sink)
    report.findings = sorted(set(sink.items))
    report.seconds = time.perf_counter() - t0
    return report
