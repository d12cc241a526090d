"""Valid-poses files: which class is visible in which image.

``<scene>/valid_poses.txt``::

    im_id 1:ripe 2:unripe        header: obj_ids:name per class column
    0 1 0                        im_id, then 1 if >= 1 instance of that class is visible
    1 1 1

One column per class, not per obj_id: with a class map (classes.json, several model sizes per class) the
header token lists the class's obj_ids, e.g. ``im_id 1,3,5:ripe 2,4,6:unripe``; columns are ordered by
their smallest obj_id. ``obj_ids`` arguments are a :class:`hwangmod.core.classes.ClassMap` or a plain list of
obj_ids (default names: one column per obj_id, as before classes.json existed).

"Visible" means ``visib_fract >= min_visib_fract`` (or ``> 0`` when min_visib_fract is 0, the default).
``<split>/valid_poses_summary.json``: per class (obj_id key) its name, the [scene_id, im_id] pairs it is
visible in, image / instance counts and fully hidden instances (visib_fract == 0); plus the threshold.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop.jsonio import save_json
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.classes import as_class_map
from hwangmod.core.errors import FormatError


def is_visible(visib_fract: float, min_visib_fract: float = 0.0) -> bool:
    return visib_fract >= min_visib_fract if min_visib_fract > 0 else visib_fract > 0


def class_columns(obj_ids) -> list[tuple[str, list[int]]]:
    """[(class name, [obj_ids])] of the valid-poses columns, ordered by their smallest obj_id."""
    cm = as_class_map(obj_ids)
    cols: dict[str, list[int]] = {}
    for o in sorted(cm):
        cols.setdefault(cm.name(o), []).append(o)
    return sorted(cols.items(), key=lambda kv: kv[1][0])


def scene_flags(scene_gt: dict, gt_info: dict, obj_ids, min_visib_fract: float = 0.0) -> dict[int, list[int]]:
    """{im_id: [flag per class column of :func:`class_columns`]}."""
    cols = class_columns(obj_ids)
    flags = {}
    for im_id in sorted(scene_gt):
        seen = {gt["obj_id"] for gt, info in zip(scene_gt[im_id], gt_info[im_id])
                if is_visible(info["visib_fract"], min_visib_fract)}
        flags[im_id] = [int(any(o in seen for o in ids)) for _, ids in cols]
    return flags


def format_valid_poses(flags: dict[int, list[int]], obj_ids) -> str:
    header = "im_id " + " ".join(f"{','.join(map(str, ids))}:{name}" for name, ids in class_columns(obj_ids))
    lines = [header] + [" ".join([str(im)] + [str(f) for f in flags[im]]) for im in sorted(flags)]
    return "\n".join(lines) + "\n"


def write_valid_poses(path, flags, obj_ids) -> None:
    """Write valid_poses.txt atomically (labelling rewrites it inside a live scene folder)."""
    write_text_atomic(path, format_valid_poses(flags, obj_ids), encoding="ascii")


def read_valid_poses(path) -> tuple[list[int], dict[int, list[int]]]:
    """-> (obj_ids of the columns, flattened in column order, {im_id: flags}); see :func:`read_valid_poses_columns`."""
    cols, flags = read_valid_poses_columns(path)
    return [o for _, ids in cols for o in ids], flags


def read_valid_poses_columns(path) -> tuple[list[tuple[str, list[int]]], dict[int, list[int]]]:
    """-> ([(class name, [obj_ids]) per column], {im_id: flags}); malformed lines raise FormatError with
    the line number."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot read: {exc}", path) from None
    if not lines or not lines[0].startswith("im_id"):
        raise FormatError("line 1: header 'im_id <obj_ids>:<name> ...' missing", path)
    try:
        cols = []
        for tok in lines[0].split()[1:]:
            ids, _, name = tok.partition(":")
            cols.append((name, [int(o) for o in ids.split(",")]))
    except ValueError:
        raise FormatError("line 1: malformed class header", path) from None
    flags = {}
    for n, line in enumerate(lines[1:], start=2):
        toks = line.split()
        if len(toks) != len(cols) + 1 or not all(t.isdigit() for t in toks) or any(t not in "01" for t in toks[1:]):
            raise FormatError(f"line {n}: expected im_id and {len(cols)} flags 0/1, got {line!r}", path)
        flags[int(toks[0])] = [int(t) for t in toks[1:]]
    return cols, flags


def split_summary(scenes: dict[int, tuple[dict, dict]], obj_ids, min_visib_fract: float = 0.0) -> dict:
    """scenes: {scene_id: (scene_gt, gt_info)} -> valid_poses_summary content (per obj_id, named by its
    class)."""
    cm = as_class_map(obj_ids)
    out = {}
    for o in sorted(cm):
        images, inst, hidden = [], 0, 0
        for sid in sorted(scenes):
            sgt, info = scenes[sid]
            for im_id in sorted(sgt):
                seen = False
                for gt, gi in zip(sgt[im_id], info[im_id]):
                    if gt["obj_id"] != o:
                        continue
                    inst += 1
                    hidden += gi["visib_fract"] == 0
                    seen |= is_visible(gi["visib_fract"], min_visib_fract)
                if seen:
                    images.append([sid, im_id])
        out[o] = {
            "name": cm.name(o),
            "images": images,
            "num_images": len(images),
            "instances": inst,
            "hidden_instances": int(hidden),
        }
    out["min_visib_fract"] = float(min_visib_fract)
    return out


def write_split_summary(path, summary: dict) -> None:
    save_json(path, summary)
