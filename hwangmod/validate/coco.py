"""COCO checks of scene_gt_coco (optional file): images listed and existing, one annotation per
instance with a non-empty mask_visib, RLE decoding to mask_visib, area, bbox (COCO ``w = x2 - x1 + 1``
of the amodal in-image mask), category_id = obj_id and the ``ignore`` flag.

Independent of the writer (hwangmod/bop/coco.py): the segmentation is decoded by pycocotools only and
compared with mask_visib pixel for pixel, the bbox is recomputed here from the amodal mask, the ignore
threshold is the toolkit's constant written here."""

from __future__ import annotations

import numpy as np

from hwangmod.bop import jsonio
from hwangmod.core.errors import FormatError
from hwangmod.validate.context import Instance, SceneContext

TOOLKIT_IGNORE_VISIB = 0.1  # calc_gt_coco.py: "ignore" = visib_fract < 0.1


def decode_rle(seg, shape: tuple[int, int]) -> tuple[int, np.ndarray]:
    """pycocotools' decode of an RLE (uncompressed ``counts`` list or compressed string) of ``shape``
    (H, W) -> (c0, the decoded columns c0 .. c1-1 as an (H, c1 - c0) bool array); every other column is
    empty. c0, c1 come from pycocotools' ``toBbox``; for an uncompressed RLE only those columns are
    decoded (the zero runs of the empty columns before and after are dropped from the first and last
    count), 6-10x faster than decoding the whole image. Raises ValueError when it is not an RLE of
    ``shape``."""
    from pycocotools import mask as mask_utils

    if not isinstance(seg, dict) or list(seg.get("size", [])) != list(shape) or "counts" not in seg:
        raise ValueError("not an RLE of this size")
    h, w = shape
    counts = seg["counts"]
    if isinstance(counts, list):
        if not all(isinstance(c, int) and c >= 0 for c in counts) or sum(counts) != h * w:
            raise ValueError("counts do not add up to the image")
        full = mask_utils.frPyObjects(seg, h, w)
    else:
        full = seg
    x, _, bw, _ = (int(v) for v in mask_utils.toBbox(full))
    if bw == 0:
        return 0, np.zeros((h, 0), bool)
    c0, c1 = x, x + bw
    if not isinstance(counts, list):
        return c0, mask_utils.decode(full)[:, c0:c1].astype(bool)
    counts = list(counts)
    counts[0] -= c0 * h  # the first run is zeros and covers the empty columns before c0
    if len(counts) % 2:  # an odd number of runs ends with zeros, which cover the empty columns after c1
        counts[-1] -= (w - c1) * h
    slab = mask_utils.decode(mask_utils.frPyObjects({"counts": counts, "size": [h, c1 - c0]}, h, c1 - c0))
    return c0, slab.astype(bool)


def coco_box(mask: np.ndarray) -> list[int]:
    """COCO's bbox of a mask, written here from the rule (not the writer's): ``[x, y, w, h]`` with
    ``w = xmax - xmin + 1``, ``h = ymax - ymin + 1`` over the set pixels (integer pixel indices),
    ``[0, 0, 0, 0]`` when the mask is empty."""
    cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
    if cols.size == 0:
        return [0, 0, 0, 0]
    return [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]


def load_coco(sc: SceneContext) -> dict | None:
    """The scene's COCO file with its three lists, or None (a warning when absent, an error when bad)."""
    p = sc.sl.scene_gt_coco
    if not p.exists():
        if sc.run.exact:
            sc.sink.warning(p, f"{p.name} is missing (optional; make it with calc_gt_coco)")
        else:
            sc.sink.tally("absent_coco")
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
        V, obj_id = inst.visib, inst.gt["obj_id"]
        vf = inst.info["visib_fract"] if inst.info is not None else None
        w = f"image {im_id} annotation {a.get('id')} (gt {inst.gt_id})"
        if a.get("category_id") != obj_id:
            sink.error(f, f"{w}: category_id {a.get('category_id')} but {gt_name} has obj_id {obj_id}")
        try:
            c0, dec = decode_rle(a["segmentation"], V.shape)
        except Exception:
            sink.error(f, f"{w}: segmentation is not a valid RLE of size {list(V.shape)}")
            continue
        bv = inst.box_visib  # mask_visib's own box: nothing of it may lie outside the decoded columns
        if not (bv[0] >= c0 and bv[2] < c0 + dec.shape[1] and np.array_equal(dec, V[:, c0 : c0 + dec.shape[1]])):
            sink.error(f, f"{w}: segmentation does not decode to mask_visib")
        area = int(np.count_nonzero(V))
        if a.get("area") != area:
            sink.error(f, f"{w}: area {a.get('area')} but mask_visib has {area} pixels")
        bbox = coco_box(inst.mask)
        if a.get("bbox") != bbox:
            sink.error(f, f"{w}: bbox {a.get('bbox')} but the mask gives {bbox} (COCO w = xmax - xmin + 1)")
        if vf is not None and bool(a.get("ignore")) != (vf < TOOLKIT_IGNORE_VISIB):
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
