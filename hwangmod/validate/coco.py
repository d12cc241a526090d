"""COCO checks of scene_gt_coco (optional file): images listed and existing, one annotation per
instance with a non-empty mask_visib, RLE decoding to mask_visib, area, bbox (COCO ``w = x2 - x1 + 1``
of the amodal in-image mask), category_id = obj_id and the ``ignore`` flag."""

from __future__ import annotations

import numpy as np

from hwangmod import boxes
from hwangmod.bop import coco as coco_mod
from hwangmod.bop import jsonio
from hwangmod.errors import FormatError
from hwangmod.validate.context import Instance, SceneContext


def _rle_key(rle: dict) -> bytes:
    from pycocotools import mask as mask_utils

    h, w = rle["size"]
    return mask_utils.frPyObjects(rle, h, w)["counts"]


def _encode_key(mask_bool: np.ndarray) -> bytes:
    from pycocotools import mask as mask_utils

    return mask_utils.encode(np.asfortranarray(mask_bool.astype(np.uint8)))["counts"]


def load_coco(sc: SceneContext) -> dict | None:
    """The scene's COCO file with its three lists, or None (a warning when absent, an error when bad)."""
    p = sc.sl.scene_gt_coco
    if not p.exists():
        sc.sink.warning(p, f"{p.name} is missing (optional; make it with calc_gt_coco)")
        return None
    try:
        coco = jsonio.load_json(p)
        for k in ("images", "annotations", "categories"):
            if not isinstance(coco.get(k) if isinstance(coco, dict) else None, list):
                raise FormatError(f"missing list '{k}'", p)
        return coco
    except FormatError as exc:
        sc.sink.format_error(exc)
        return None


def coco_by_image(sc: SceneContext, coco: dict) -> dict[int, list]:
    """{image_id: [annotation]} of the well-formed annotations (malformed ones are reported)."""
    out: dict[int, list] = {}
    for a in coco["annotations"]:
        if not isinstance(a, dict) or "image_id" not in a or "segmentation" not in a:
            sc.sink.error(sc.sl.scene_gt_coco, f"annotation {a.get('id') if isinstance(a, dict) else a!r}: malformed")
            continue
        out.setdefault(a["image_id"], []).append(a)
    return out


def check_coco_image(sc: SceneContext, im_id: int, anns: list, expected: list[Instance]) -> None:
    """The annotations of one image against its instances with a non-empty mask_visib, in gt order."""
    f, sink = sc.sl.scene_gt_coco, sc.sink
    gt_name = sc.sl.scene_gt.name
    if len(anns) != len(expected):
        sink.error(f, f"image {im_id}: {len(anns)} annotations but {len(expected)} instances have a non-empty mask_visib")
        return
    for a, inst in zip(anns, expected):
        V, obj_id, vf = inst.visib, inst.gt["obj_id"], inst.info["visib_fract"]
        w = f"image {im_id} annotation {a.get('id')} (gt {inst.gt_id})"
        if a.get("category_id") != obj_id:
            sink.error(f, f"{w}: category_id {a.get('category_id')} but {gt_name} has obj_id {obj_id}")
        try:
            seg = a["segmentation"]
            # canonical uncompressed RLE (the toolkit's) compares as a list; anything else via pycocotools
            same = (isinstance(seg, dict) and seg.get("counts") == coco_mod.binary_mask_to_rle(V)["counts"]
                    and list(seg.get("size", [])) == list(V.shape)) or _rle_key(seg) == _encode_key(V)
        except Exception:
            sink.error(f, f"{w}: segmentation is not a valid RLE of size {list(V.shape)}")
            continue
        if not same:
            sink.error(f, f"{w}: segmentation does not decode to mask_visib")
        area = int(np.count_nonzero(V))
        if a.get("area") != area:
            sink.error(f, f"{w}: area {a.get('area')} but mask_visib has {area} pixels")
        bbox = [0, 0, 0, 0] if inst.box is None else boxes.to_coco_xywh(inst.box)
        if a.get("bbox") != bbox:
            sink.error(f, f"{w}: bbox {a.get('bbox')} but the mask gives {bbox} (COCO w = xmax - xmin + 1)")
        if bool(a.get("ignore")) != (vf < coco_mod.IGNORE_VISIB_FRACT):
            sink.error(f, f"{w}: ignore is {a.get('ignore')} but visib_fract is {vf:.3f}")


def check_coco_images(sc: SceneContext, coco: dict) -> None:
    """'images' lists exactly the scene's images, with existing files; annotations name no other image."""
    f, sink, im_ids = sc.sl.scene_gt_coco, sc.sink, sc.im_ids
    gt_name = sc.sl.scene_gt.name
    listed = {im.get("id"): im for im in coco["images"] if isinstance(im, dict)}
    for im_id in im_ids:
        im = listed.get(im_id)
        if im is None:
            sink.error(f, f"image {im_id} is not listed in 'images'")
            continue
        if not (sc.sl.dir / str(im.get("file_name", ""))).exists():
            sink.error(f, f"image {im_id}: file_name {im.get('file_name')!r} does not exist")
    for k in sorted(set(listed) - set(im_ids), key=str):
        sink.error(f, f"image {k} is listed but not in {gt_name}")
    anns_ids = {a.get("image_id") for a in coco["annotations"] if isinstance(a, dict)}
    for k in sorted(anns_ids - set(im_ids), key=str):
        sink.error(f, f"annotations refer to image {k}, which is not in {gt_name}")
