"""``hwangmod export coco``: one COCO instances file per split, in COCO's own layout.

::

    OUT/annotations/instances_S.json   images, annotations, categories (ripe id 1, unripe id 2)
    OUT/S/KEY.jpg                      the images (copied, or hard-linked with ``link``); file_name = KEY.jpg

Per annotation: ``segmentation`` of the **visible** mask — polygons on pixel edges
(:func:`polygons.edge_polygons`; holes filled, the only loss) or, with ``seg="rle"``, compressed RLE (exact;
Detectron2 then needs ``INPUT.MASK_FORMAT = "bitmask"``); ``bbox`` the visible box ``[x, y, w, h]`` float with
COCO's ``w = x2 - x1 + 1``; ``area`` the visible pixel count; ``obj_id``, ``gt_id``, ``visib_fract``.
Category ids are the class index + 1 (:func:`common.export_class_names`: for citrus the paper's, so a
contiguous mapping of sorted ids gives ripe 0, unripe 1; for other objects one class per obj_id, named
``obj_XXXXXX`` where no classes.json names it).

Low visibility (``visib_fract < 0.1``, :data:`hwangmod.bop.coco.IGNORE_VISIB_FRACT`), by ``ignore``:
``crowd`` (default) writes ``iscrowd = 1`` — Detectron2's mapper drops crowd instances from training,
MMDetection makes them ignore regions, COCOeval never counts them; ``flag`` writes ``iscrowd = 0`` and
``"ignore": 1`` (the BOP toolkit's scene_gt_coco rule; MMDetection skips them, but Detectron2's
``load_coco_json`` asserts ``ignore == 0`` and refuses the file); ``drop`` leaves them out.
A dataset without masks (another tool's, such as BOP's LM-O test images: no ``mask_visib/``) is exported
with boxes only: each annotation's ``bbox`` and ``area`` come from scene_gt_info (``bbox_visib``,
``px_count_visib``) and it has no ``segmentation`` key (Detectron2 and MMDetection train boxes from such
a file); one warning says so. ``amodal`` needs the masks, and a dataset where some selected scenes have
masks and others none is refused as a broken copy (one line naming the first scene without them).
``amodal`` adds ``segmentation_amodal`` (RLE of the in-image amodal mask) and ``bbox_amodal`` (from
``bbox_obj``, may extend past the image); ``pose`` adds ``cam_R_m2c`` (row-major), ``cam_t_m2c`` (mm) per
annotation and ``cam_K``, ``depth_scale`` per image. Loaders ignore keys they do not know.
"""

from __future__ import annotations

import json

import numpy as np
from pycocotools import mask as mask_util

from hwangmod.bop import images
from hwangmod.bop.coco import IGNORE_VISIB_FRACT
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.classes import CLASS_ORDER
from hwangmod.core.errors import HwangmodError
from hwangmod.export import common
from hwangmod.export.masks import VisibleMasks
from hwangmod.export.polygons import edge_polygons

SEG_KINDS = ("polygon", "rle")
IGNORE_MODES = ("crowd", "flag", "drop")
ANNOTATIONS = "annotations"


def instances_file(split: str) -> str:
    return f"instances_{split}.json"


def categories(names=CLASS_ORDER) -> list[dict]:
    """COCO categories of the export's class list (:func:`common.export_class_names`): id = index + 1."""
    sup = "citrus" if all(n in CLASS_ORDER for n in names) else "object"
    return [{"id": i + 1, "name": n, "supercategory": sup} for i, n in enumerate(names)]


def rle(mask: np.ndarray) -> dict:
    """Compressed COCO RLE {"size": [H, W], "counts": str} of a bool mask."""
    r = mask_util.encode(np.asfortranarray(np.asarray(mask, np.uint8)))
    return {"size": [int(v) for v in r["size"]], "counts": r["counts"].decode("ascii")}


def _annotation(rec, inst, src, vm: VisibleMasks, ann_id: int, image_id: int, seg: str, ignore: str, amodal: bool,
                pose: bool):
    low = inst.visib_fract < IGNORE_VISIB_FRACT
    if low and ignore == "drop":
        return None
    x1, y1, x2, y2 = common.visible_box(inst.info)
    a = {"id": ann_id, "image_id": image_id, "category_id": src.class_index(inst.obj_id) + 1,
         "area": int(inst.info["px_count_visib"]),
         "bbox": [float(x1), float(y1), float(x2 - x1), float(y2 - y1)],
         "iscrowd": int(low and ignore == "crowd"),
         "obj_id": inst.obj_id, "gt_id": inst.gt_id, "visib_fract": inst.visib_fract}
    if vm is not None:  # a scene without masks: boxes only
        a["segmentation"] = vm.rle(rec.im_id, inst) if seg == "rle" else edge_polygons(*vm.crop(rec.im_id, inst))
    if ignore == "flag":
        a["ignore"] = int(low)
    if amodal:
        a["segmentation_amodal"] = rle(images.load_mask(rec.layout.mask(rec.im_id, inst.gt_id)))
        bx, by, bw, bh = (int(v) for v in inst.info["bbox_obj"])
        a["bbox_amodal"] = [float(bx), float(by), float(bw + 1), float(bh + 1)]
    if pose:
        a["cam_R_m2c"] = [float(v) for v in np.asarray(inst.gt["cam_R_m2c"], float).ravel()]
        a["cam_t_m2c"] = [float(v) for v in np.asarray(inst.gt["cam_t_m2c"], float).ravel()]
    return a


def export_coco(dataset, out, splits=None, seg: str = "polygon", ignore: str = "crowd", min_visib: float = 0.0,
                amodal: bool = False, pose: bool = False, link: bool = False, force: bool = False) -> dict:
    """Write ``OUT/annotations/instances_<split>.json`` and the images of each split; returns counts."""
    if seg not in SEG_KINDS:
        raise HwangmodError(f"--seg must be one of {', '.join(SEG_KINDS)}, got {seg!r}")
    if ignore not in IGNORE_MODES:
        raise HwangmodError(f"--ignore must be one of {', '.join(IGNORE_MODES)}, got {ignore!r}")
    src = common.Source(dataset, splits, need_masks=False)
    bare = [(s, sid) for s, sid in src.scenes if not src.has_masks(s, sid)]
    if bare and (amodal or len(bare) < len(src.scenes)):
        src.require_masks()  # --amodal needs masks; some scenes with and some without: a broken copy
    out = common.prepare_out(out, (ANNOTATIONS, *src.splits), force, src.dl.root)
    (out / ANNOTATIONS).mkdir(exist_ok=True)
    counts = {}
    bar = common.progress(None, "coco")
    for split in src.splits:
        (out / split).mkdir(exist_ok=True)
        doc = {"info": {"description": f"{src.dl.root.name} {split}, exported by hwangmod", "version": "1.0"},
               "licenses": [], "categories": categories(src.class_names), "images": [], "annotations": []}
        for s, sid in src.scenes:
            if s != split:
                continue
            recs = src.images(split, sid)
            vm = VisibleMasks(recs[0].scene) if recs and (s, sid) not in bare else None
            for rec in recs:
                rgb = rec.rgb
                name = f"{rec.key}{rgb.suffix}"
                common.place(rgb, out / split / name, link)
                W, H = images.header_size(rgb)
                image_id = len(doc["images"]) + 1
                im = {"id": image_id, "file_name": name, "width": W, "height": H,
                      "scene_id": rec.scene_id, "im_id": rec.im_id}
                if pose:
                    im["cam_K"] = [float(v) for v in np.asarray(rec.camera["cam_K"], float).ravel()]
                    im["depth_scale"] = float(rec.camera["depth_scale"])
                doc["images"].append(im)
                for inst in rec.instances(min_visib):
                    a = _annotation(rec, inst, src, vm, len(doc["annotations"]) + 1, image_id, seg, ignore, amodal, pose)
                    if a is not None:
                        doc["annotations"].append(a)
                bar.update(1)
        write_text_atomic(out / ANNOTATIONS / instances_file(split), json.dumps(doc, separators=(",", ":")))
        counts[split] = {"images": len(doc["images"]), "annotations": len(doc["annotations"])}
    bar.close()
    if bare:
        import warnings

        warnings.warn(f"the dataset has no masks ({len(bare)} scenes): annotations carry boxes from scene_gt_info "
                      "(bbox_visib, px_count_visib) and no segmentation", stacklevel=2)
    src.warn()
    return counts
