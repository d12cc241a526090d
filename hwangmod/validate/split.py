"""Valid-poses and split-level checks: a scene's valid_poses file, the split's valid_poses_summary and
the test targets, each recomputed from gt_info (``visib`` = {scene_id: {im_id: [(obj_id, visib_fract)]}},
the only numbers kept across scenes)."""

from __future__ import annotations

import json
from pathlib import Path

from hwangmod.bop import jsonio, layout, targets, valid_poses
from hwangmod.errors import FormatError
from hwangmod.validate.context import RunContext, SceneContext
from hwangmod.validate.report import Sink


def _as_scenes(visib: dict) -> dict[int, tuple[dict, dict]]:
    """{scene_id: (scene_gt-like, scene_gt_info-like)} holding only obj_id and visib_fract."""
    return {sid: ({i: [{"obj_id": o} for o, _ in v] for i, v in ims.items()},
                  {i: [{"visib_fract": f} for _, f in v] for i, v in ims.items()}) for sid, ims in visib.items()}


def check_valid_poses(sc: SceneContext) -> None:
    """valid_poses.txt (hwangmod's extension, optional): header classes and per-image flags."""
    p, sink = sc.sl.valid_poses, sc.sink
    if not p.exists():
        return
    try:
        obj_ids, flags = valid_poses.read_valid_poses(p)
    except FormatError as exc:
        sink.format_error(exc)
        return
    if sorted(obj_ids) != sorted(sc.run.obj_ids):
        sink.error(p, f"header classes {obj_ids} differ from {layout.MODELS_INFO} {sorted(sc.run.obj_ids)}")
        return
    want = valid_poses.scene_flags({i: sc.gt[i] for i in sc.im_ids}, sc.info, obj_ids, sc.run.min_visib_fract)
    for im_id in sorted(set(want) | set(flags)):
        if flags.get(im_id) != want.get(im_id):
            sink.error(p, f"image {im_id}: flags {flags.get(im_id)} but gt_info gives {want.get(im_id)}")


def check_split_level(root: Path, split: str, visib: dict, ctx: RunContext, sink: Sink) -> None:
    """Stray and temporary folders in the split, and its valid_poses_summary against the scenes."""
    dl = layout.DatasetLayout(root)
    for d in sorted(dl.split_dir(split).iterdir()):
        if d.name.startswith(".tmp-"):
            sink.warning(d, "temporary folder of an interrupted render (rerun the job to finish it)")
        elif d.is_dir() and not layout.SCENE_DIR_RE.match(d.name):
            sink.warning(d, "folder is not a 6-digit scene id")
    sp = dl.valid_poses_summary(split)
    if not sp.exists():
        return
    try:
        got = jsonio.load_json(sp)
    except FormatError as exc:
        sink.format_error(exc)
        return
    want = json.loads(jsonio.dumps(valid_poses.split_summary(_as_scenes(visib), ctx.obj_ids, ctx.min_visib_fract)))
    for k in sorted(set(want) | set(got)):
        if want.get(k) != got.get(k):
            if isinstance(want.get(k), dict) and isinstance(got.get(k), dict):
                diff = [f for f in want[k] if want[k].get(f) != got[k].get(f)]
                sink.error(sp, f"class {k}: {', '.join(diff)} disagree with the scenes' gt_info")
            else:
                sink.error(sp, f"entry {k!r} disagrees with the scenes' gt_info")


def check_targets(root: Path, split: str, visib: dict, sink: Sink) -> None:
    """test_targets_bop19 (required for a test split, as a warning): inst_count per (scene, image, obj)."""
    path = layout.DatasetLayout(root).targets("bop19")
    if not path.exists():
        sink.warning(path, f"test targets are missing for test split {split}")
        return
    try:
        tg = jsonio.load_targets(path)
    except FormatError as exc:
        sink.format_error(exc)
        return
    want = {(t["scene_id"], t["im_id"], t["obj_id"]): t["inst_count"] for t in targets.targets_bop19(_as_scenes(visib))}
    got = {(t["scene_id"], t["im_id"], t["obj_id"]): t["inst_count"] for t in tg}
    listed_images = {k[:2] for k in got}
    for k, n in sorted(got.items()):
        if want.get(k) != n:
            sink.error(path, f"scene {k[0]} image {k[1]} obj {k[2]}: inst_count {n} but gt_info gives "
                             f"{want.get(k, 0)} instances with visib_fract >= {targets.TARGET_MIN_VISIB}")
    for k in sorted(set(want) - set(got)):
        if k[:2] in listed_images:
            sink.error(path, f"scene {k[0]} image {k[1]}: obj {k[2]} is missing ({want[k]} eligible instances)")
