"""Valid-poses and split-level checks: a scene's valid_poses file, the split's valid_poses_summary, the
test targets, and what the dataset root and split folders hold.

The expectations are computed here, from the rules as docs/format.md and the BOP reference state them,
**not** with the writer's functions (hwangmod/bop/valid_poses.py, targets.py): a wrong rule in the writer
then disagrees with the validator instead of reproducing itself. Only the files' parsers are shared.

* visible (valid poses): ``visib_fract >= min_visib_fract`` when the split's threshold is > 0, else
  ``visib_fract > 0``; a class is flagged in an image when at least one of its instances is visible; one
  column per class of the dataset's class map (classes.json), holding every obj_id of that class;
* summary, per class: the [scene_id, im_id] pairs it is visible in, their number, its instances, its
  fully hidden instances (``visib_fract == 0``), its name (hwangmod.core.classes), plus the threshold;
* test targets (the toolkit's ``enumerate_test_targets.py``): one bop19 entry per (scene, image, obj_id)
  with ``inst_count`` = instances of ``visib_fract >= 0.1`` (none: no entry); bop24 lists the images
  with at least one bop19 entry.

``visib`` = {scene_id: {im_id: [(obj_id, visib_fract)]}} is the only data kept across scenes.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop import jsonio, layout, valid_poses
from hwangmod.core.classes import as_class_map
from hwangmod.core.errors import FormatError
from hwangmod.validate.context import RunContext, SceneContext
from hwangmod.validate.report import Sink

TOOLKIT_TARGET_VISIB = 0.1  # enumerate_test_targets.py: an instance is a target when visib_fract >= 0.1


def _visible(vf: float, threshold: float) -> bool:
    return vf >= threshold if threshold > 0 else vf > 0


def expected_columns(classes) -> list[tuple[str, list[int]]]:
    """[(class, [obj_ids])] sorted by their smallest obj_id: the columns valid_poses.txt must have."""
    cm = as_class_map(classes)
    cols: dict = {}
    for o in sorted(cm):
        cols.setdefault(cm.name(o), []).append(o)
    return sorted(cols.items(), key=lambda kv: kv[1][0])


def expected_flags(pairs: dict[int, list[tuple[int, float]]], classes, threshold: float) -> dict[int, list[int]]:
    """{im_id: [0/1 per class column]} from {im_id: [(obj_id, visib_fract)]}."""
    cols = expected_columns(classes)
    return {im: [int(any(o in ids and _visible(vf, threshold) for o, vf in lst)) for _, ids in cols]
            for im, lst in pairs.items()}


def expected_summary(visib: dict, classes, threshold: float) -> dict:
    """valid_poses_summary content with string keys (as loaded from JSON): per obj_id, named by its class."""
    cm = as_class_map(classes)
    out: dict = {}
    for c in sorted(cm):
        images, inst, hidden = [], 0, 0
        for sid in sorted(visib):
            for im in sorted(visib[sid]):
                mine = [vf for o, vf in visib[sid][im] if o == c]
                inst += len(mine)
                hidden += sum(vf == 0 for vf in mine)
                if any(_visible(vf, threshold) for vf in mine):
                    images.append([sid, im])
        out[str(c)] = {"name": cm.name(c), "images": images, "num_images": len(images),
                       "instances": inst, "hidden_instances": hidden}
    out["min_visib_fract"] = float(threshold)
    return out


def expected_targets(visib: dict) -> dict[tuple[int, int, int], int]:
    """{(scene_id, im_id, obj_id): inst_count} of the toolkit's bop19 targets."""
    out: dict = {}
    for sid, ims in visib.items():
        for im, lst in ims.items():
            for o, vf in lst:
                if vf >= TOOLKIT_TARGET_VISIB:
                    out[(sid, im, o)] = out.get((sid, im, o), 0) + 1
    return out


def check_valid_poses(sc: SceneContext) -> None:
    """valid_poses.txt (hwangmod's extension, optional): header classes and per-image flags."""
    p, sink = sc.sl.valid_poses, sc.sink
    if not p.exists():
        return
    try:
        cols, flags = valid_poses.read_valid_poses_columns(p)
    except FormatError as exc:
        sink.format_error(exc)
        return
    want_cols = expected_columns(sc.run.obj_ids)
    if sorted(cols) != sorted(want_cols):
        sink.error(p, f"header classes {_fmt_cols(cols)} differ from the dataset's classes {_fmt_cols(want_cols)}")
        return
    pairs = {i: [(g["obj_id"], gi["visib_fract"]) for g, gi in zip(sc.gt[i], sc.info[i])] for i in sc.im_ids}
    want = expected_flags(pairs, sc.run.obj_ids, sc.run.min_visib_fract)
    order = [want_cols.index(c) for c in cols]  # the file's column order
    want = {i: [f[k] for k in order] for i, f in want.items()}
    for im_id in sorted(set(want) | set(flags)):
        if flags.get(im_id) != want.get(im_id):
            sink.error(p, f"image {im_id}: flags {flags.get(im_id)} but gt_info gives {want.get(im_id)}")


def _fmt_cols(cols) -> str:
    return " ".join(f"{','.join(map(str, ids))}:{name}" for name, ids in cols)


def _toolkit_scene_dir(name: str) -> str | None:
    """None when the toolkit reads folder ``name`` of a split correctly (``int(name)`` formatted back as
    ``{:06d}`` gives the name); else why it fails."""
    try:
        sid = int(name)
    except ValueError:
        return "not a scene id: the toolkit's get_present_scene_ids int()s every folder name and crashes"
    if f"{sid:06d}" != name:
        return f"scene folder name is not 6 digits: the toolkit reads it as scene {sid} and looks for {sid:06d}/"
    return None


def check_split_folders(root: Path, split: str, sink: Sink) -> None:
    """What a split folder holds, as the toolkit sees it (glob('*') skips hidden names,
    get_present_scene_ids keeps only folders and int()s them): a folder it misreads is an error, a stray
    file it ignores a warning, a temporary folder of an interrupted render a warning."""
    dl = layout.DatasetLayout(root)
    for d in sorted(dl.split_dir(split).iterdir()):
        if d.name.startswith(".tmp-"):
            sink.warning(d, "temporary folder of an interrupted render (rerun the job to finish it)")
        elif d.name.startswith("."):
            continue
        elif d.is_dir() and not layout.SCENE_DIR_RE.match(d.name):
            why = _toolkit_scene_dir(d.name)
            if why:
                sink.error(d, why)
            else:
                sink.warning(d, "scene id beyond 6 digits: read by the toolkit but not checked by hwangmod")
        elif not d.is_dir() and d.name not in layout.SPLIT_FILES:
            sink.warning(d, "stray file in a split folder (ignored by the toolkit)")


def check_root_files(root: Path, sink: Sink) -> None:
    """Non-hidden files at the dataset root that are neither BOP's nor hwangmod's (warnings: the toolkit
    never lists the root, so they are harmless but suspicious)."""
    for f in sorted(Path(root).iterdir()):
        if not f.name.startswith(".") and f.is_file() and f.name not in layout.ROOT_FILES:
            sink.warning(f, "stray file at the dataset root (not a BOP or hwangmod file)")


def check_split_level(root: Path, split: str, visib: dict, ctx: RunContext, sink: Sink) -> None:
    """Folders of the split, and its valid_poses_summary against the scenes."""
    check_split_folders(root, split, sink)
    sp = layout.DatasetLayout(root).valid_poses_summary(split)
    if not sp.exists():
        return
    try:
        got = jsonio.load_json(sp)
    except FormatError as exc:
        sink.format_error(exc)
        return
    if not isinstance(got, dict):
        sink.error(sp, "expected a JSON object")
        return
    want = expected_summary(visib, ctx.obj_ids, ctx.min_visib_fract)
    for k in sorted(set(want) | set(got)):
        if want.get(k) != got.get(k):
            if isinstance(want.get(k), dict) and isinstance(got.get(k), dict):
                diff = [f for f in want[k] if want[k].get(f) != got[k].get(f)]
                sink.error(sp, f"class {k}: {', '.join(diff)} disagree with the scenes' gt_info")
            else:
                sink.error(sp, f"entry {k!r} disagrees with the scenes' gt_info")


def check_targets(root: Path, split: str, visib: dict, sink: Sink, skip=()) -> None:
    """test_targets_bop19 (required for a test split, as a warning): inst_count per (scene, image, obj);
    test_targets_bop24 (optional): the images with at least one target, among the images it lists' scenes.
    Targets of the scenes ``skip`` (no scene_gt_info to judge them by) are not checked."""
    dl = layout.DatasetLayout(root)
    path = dl.targets("bop19")
    if not path.exists():
        sink.warning(path, f"test targets are missing for test split {split}")
        return
    try:
        tg = jsonio.load_targets(path)
    except FormatError as exc:
        sink.format_error(exc)
        return
    want = expected_targets(visib)
    got = {(t["scene_id"], t["im_id"], t["obj_id"]): t["inst_count"] for t in tg if t["scene_id"] not in skip}
    listed_images = {k[:2] for k in got}
    for k, n in sorted(got.items()):
        if want.get(k) != n:
            sink.error(path, f"scene {k[0]} image {k[1]} obj {k[2]}: inst_count {n} but gt_info gives "
                             f"{want.get(k, 0)} instances with visib_fract >= {TOOLKIT_TARGET_VISIB}")
    for k in sorted(set(want) - set(got)):
        if k[:2] in listed_images:
            sink.error(path, f"scene {k[0]} image {k[1]}: obj {k[2]} is missing ({want[k]} eligible instances)")
    p24 = dl.targets("bop24")
    if not p24.exists():
        return
    try:
        t24 = jsonio.load_json(p24)
        got24 = {(int(t["scene_id"]), int(t["im_id"])) for t in t24 if int(t["scene_id"]) not in skip}
    except FormatError as exc:
        sink.format_error(exc)
        return
    except (TypeError, KeyError, ValueError):
        sink.error(p24, "expected a list of {\"im_id\", \"scene_id\"} entries")
        return
    want24 = {k[:2] for k in want}
    for s, im in sorted(got24 - want24):
        sink.error(p24, f"scene {s} image {im}: listed but no instance has visib_fract >= {TOOLKIT_TARGET_VISIB}")
    for s, im in sorted((want24 & listed_images) - got24):
        sink.error(p24, f"scene {s} image {im}: has targets in {path.name} but is not listed")
