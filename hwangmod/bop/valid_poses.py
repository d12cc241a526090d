"""Valid-poses files: which class is visible in which image.

``<scene>/valid_poses.txt``::

    im_id 1:ripe 2:unripe        header: obj_id:name per class column
    0 1 0                        im_id, then 1 if >= 1 instance of that class is visible
    1 1 1

"Visible" means ``visib_fract >= min_visib_fract`` (or ``> 0`` when min_visib_fract is 0, the default).
``<split>/valid_poses_summary.json``: per class (obj_id key) its name, the [scene_id, im_id] pairs it is
visible in, image / instance counts and fully hidden instances (visib_fract == 0); plus the threshold.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.atomic import write_text_atomic
from hwangmod.bop.jsonio import save_json
from hwangmod.classes import class_name
from hwangmod.errors import FormatError


def is_visible(visib_fract: float, min_visib_fract: float = 0.0) -> bool:
    return visib_fract >= min_visib_fract if min_visib_fract > 0 else visib_fract > 0


def scene_flags(scene_gt: dict, gt_info: dict, obj_ids, min_visib_fract: float = 0.0) -> dict[int, list[int]]:
    """{im_id: [flag per obj_id in obj_ids]}."""
    obj_ids = sorted(obj_ids)
    flags = {}
    for im_id in sorted(scene_gt):
        vis = {o: 0 for o in obj_ids}
        for gt, info in zip(scene_gt[im_id], gt_info[im_id]):
            if gt["obj_id"] in vis and is_visible(info["visib_fract"], min_visib_fract):
                vis[gt["obj_id"]] = 1
        flags[im_id] = [vis[o] for o in obj_ids]
    return flags


def format_valid_poses(flags: dict[int, list[int]], obj_ids) -> str:
    header = "im_id " + " ".join(f"{o}:{class_name(o)}" for o in sorted(obj_ids))
    lines = [header] + [" ".join([str(im)] + [str(f) for f in flags[im]]) for im in sorted(flags)]
    return "\n".join(lines) + "\n"


def write_valid_poses(path, flags, obj_ids) -> None:
    """Write valid_poses.txt atomically (labelling rewrites it inside a live scene folder)."""
    write_text_atomic(path, format_valid_poses(flags, obj_ids), encoding="ascii")


def read_valid_poses(path) -> tuple[list[int], dict[int, list[int]]]:
    """-> (obj_ids, {im_id: flags}); malformed lines raise FormatError with the line number."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except FileNotFoundError:
        raise FormatError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot read: {exc}", path) from None
    if not lines or not lines[0].startswith("im_id"):
        raise FormatError("line 1: header 'im_id <obj_id>:<name> ...' missing", path)
    try:
        obj_ids = [int(tok.split(":")[0]) for tok in lines[0].split()[1:]]
    except ValueError:
        raise FormatError("line 1: malformed class header", path) from None
    flags = {}
    for n, line in enumerate(lines[1:], start=2):
        toks = line.split()
        if len(toks) != len(obj_ids) + 1 or not all(t.isdigit() for t in toks) or any(t not in "01" for t in toks[1:]):
            raise FormatError(f"line {n}: expected im_id and {len(obj_ids)} flags 0/1, got {line!r}", path)
        flags[int(toks[0])] = [int(t) for t in toks[1:]]
    return obj_ids, flags


def split_summary(scenes: dict[int, tuple[dict, dict]], obj_ids, min_visib_fract: float = 0.0) -> dict:
    """scenes: {scene_id: (scene_gt, gt_info)} -> valid_poses_summary content."""
    out = {}
    for o in sorted(obj_ids):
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
            "name": class_name(o),
            "images": images,
            "num_images": len(images),
            "instances": inst,
            "hidden_instances": int(hidden),
        }
    out["min_visib_fract"] = float(min_visib_fract)
    return out


def write_split_summary(path, summary: dict) -> None:
    save_json(path, summary)
