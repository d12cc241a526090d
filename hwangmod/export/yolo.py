"""``hwangmod export yolo``: the Ultralytics layout.

::

    OUT/data.yaml                      path, train, val, names {0: ripe, 1: unripe}
    OUT/images/{train,val}/KEY.jpg     copied (or hard-linked with ``link``) from the dataset's rgb/
    OUT/labels/{train,val}/KEY.txt     one line per instance, normalised to [0, 1] by width / height

``detect``: ``cls cx cy w h`` of the **visible** box (BOP ``bbox_visib`` as pixel edges: x2 = x + w + 1).
``segment``: ``cls x1 y1 x2 y2 ...``, the visible mask as one ring (:func:`polygons.yolo_polygon`).
``cls`` is the export's class index (:func:`common.export_class_names`: the paper's ripe 0, unripe 1 for
citrus; one class per obj_id, ``obj_XXXXXX``, for objects no classes.json names). Instances
with ``visib_fract < min_visib`` (and those with no visible pixel) are left out; an image left without
instances keeps an empty label file (a background image). Whole scenes go to train or val
(:func:`common.assign_parts`); with no val scene, data.yaml's val is the train folder.
"""

from __future__ import annotations

from pathlib import Path

from hwangmod.bop import images
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.classes import CLASS_ORDER
from hwangmod.core.errors import HwangmodError
from hwangmod.export import common
from hwangmod.export.masks import VisibleMasks
from hwangmod.export.polygons import yolo_polygon

TASKS = ("detect", "segment")
DATA_YAML = "data.yaml"
OWNED = ("images", "labels", DATA_YAML)


def detect_line(cls: int, box, W: int, H: int) -> str:
    """``cls cx cy w h`` of a pixel-edge box [x1, y1, x2, y2], normalised."""
    x1, y1, x2, y2 = box
    return f"{cls} {(x1 + x2) / 2 / W:.6f} {(y1 + y2) / 2 / H:.6f} {(x2 - x1) / W:.6f} {(y2 - y1) / H:.6f}"


def segment_line(cls: int, ring, W: int, H: int) -> str:
    return f"{cls} " + " ".join(f"{x / W:.6f} {y / H:.6f}" for x, y in ring)


def _label_lines(rec: common.ImageRecord, src: common.Source, task: str, min_visib: float,
                 vm: VisibleMasks | None) -> list[str]:
    lines = []
    W, H = images.header_size(rec.rgb)
    for inst in rec.instances(min_visib):
        cls = src.class_index(inst.obj_id)
        if task == "detect":
            lines.append(detect_line(cls, common.visible_box(inst.info), W, H))
        else:
            ring = yolo_polygon(*vm.crop(rec.im_id, inst))
            if ring is not None:
                lines.append(segment_line(cls, ring, W, H))
    return lines


def data_yaml(out: Path, have_val: bool, class_names=CLASS_ORDER) -> str:
    names = "\n".join(f"  {i}: {n}" for i, n in enumerate(class_names))
    val = "images/val" if have_val else "images/train  # no scene was held out (--val 0)"
    return (f"# written by hwangmod export yolo\npath: {out.resolve()}\ntrain: images/train\nval: {val}\n"
            f"nc: {len(class_names)}\nnames:\n{names}\n")


def export_yolo(dataset, out, splits=None, task: str = "detect", min_visib: float = 0.1, val: float = 0.2,
                seed: int = 0, link: bool = False, force: bool = False) -> dict:
    """Write the Ultralytics layout of ``dataset`` into ``out``; returns counts per part."""
    if task not in TASKS:
        raise HwangmodError(f"--task must be one of {', '.join(TASKS)}, got {task!r}")
    src = common.Source(dataset, splits, need_masks=task == "segment")
    parts = common.assign_parts(src.scenes, val, seed)
    out = common.prepare_out(out, OWNED, force, src.dl.root)
    for part in (common.TRAIN, common.VAL):
        (out / "images" / part).mkdir(parents=True, exist_ok=True)
        (out / "labels" / part).mkdir(parents=True, exist_ok=True)
    counts = {p: {"images": 0, "instances": 0} for p in (common.TRAIN, common.VAL)}
    bar = common.progress(None, "yolo")
    for split, sid in src.scenes:
        part = parts[(split, sid)]
        recs = src.images(split, sid)
        vm = VisibleMasks(recs[0].scene) if recs and task == "segment" else None
        for rec in recs:
            rgb = rec.rgb
            common.place(rgb, out / "images" / part / f"{rec.key}{rgb.suffix}", link)
            lines = _label_lines(rec, src, task, min_visib, vm)
            (out / "labels" / part / f"{rec.key}.txt").write_text("".join(line + "\n" for line in lines))
            counts[part]["images"] += 1
            counts[part]["instances"] += len(lines)
            bar.update(1)
    bar.close()
    write_text_atomic(out / DATA_YAML, data_yaml(out, counts[common.VAL]["images"] > 0, src.class_names))
    src.warn()
    return counts
