"""scene_gt_coco.json as the toolkit's calc_gt_coco.py writes it.

* segmentation: **uncompressed** RLE of mask_visib (column-major, counts start with zeros);
* bbox: from the in-image amodal mask, COCO style ``w = xmax - xmin + 1`` (differs from gt_info by +1);
* category_id = obj_id; ``ignore`` = visib_fract < 0.1; annotation ids start at 1 per scene and count
  only emitted annotations; instances with an empty mask_visib are skipped.
Dates are fixed (no wall-clock time) so identical scenes give identical files.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import boxes

IGNORE_VISIB_FRACT = 0.1


def binary_mask_to_rle(mask: np.ndarray) -> dict:
    """Uncompressed COCO RLE: {"counts": [...], "size": [H, W]}, Fortran order, first run = zeros.

    Only the columns between the first and last set pixel are scanned (the rest are one zero run), so the
    cost follows the object's width, not the image's.
    """
    m = np.asarray(mask, bool)
    H, W = m.shape
    cols = np.flatnonzero(m.any(axis=0))
    if cols.size == 0:
        return {"counts": [H * W] if H * W else [], "size": [int(H), int(W)]}
    c0, c1 = int(cols[0]), int(cols[-1]) + 1
    flat = m[:, c0:c1].ravel(order="F")
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    counts = np.diff(np.concatenate([[0], change, [flat.size]])).tolist()
    lead, trail = c0 * H, (W - c1) * H
    if flat[0]:
        counts = [lead] + counts  # a zero-length first run when the very first pixel is set
    else:
        counts[0] += lead
    if trail:
        if flat[-1]:
            counts.append(trail)
        else:
            counts[-1] += trail
    return {"counts": counts, "size": [int(H), int(W)]}


def coco_bbox(mask: np.ndarray) -> list[int]:
    """bbox_from_binary_mask: [x, y, w, h] with w = xmax - xmin + 1 (COCO); [0, 0, 0, 0] when empty."""
    box = boxes.mask_bbox(mask)
    return [0, 0, 0, 0] if box is None else boxes.to_coco_xywh(box)


def scene_coco(dataset: str, split: str, obj_ids, images: list[dict], version: str = "0.1.0") -> dict:
    """Build scene_gt_coco.json.

    ``images``: per image ``{"im_id", "file_name", "width", "height", "instances": [{"obj_id",
    "mask" (in-image amodal, bool), "mask_visib" (bool), "visib_fract"}]}``.
    """
    coco = {
        "info": {
            "description": f"{dataset}_{split}",
            "url": "https://github.com/thodan/bop_toolkit",
            "version": version,
            "year": 0,
            "contributor": "",
            "date_created": "",
        },
        "licenses": [],
        "categories": [{"id": int(o), "name": str(int(o)), "supercategory": dataset} for o in sorted(obj_ids)],
        "images": [],
        "annotations": [],
    }
    ann_id = 1
    for im in images:
        coco["images"].append(
            {
                "id": int(im["im_id"]),
                "file_name": im["file_name"],
                "width": int(im["width"]),
                "height": int(im["height"]),
                "date_captured": "",
                "license": 1,
                "coco_url": "",
                "flickr_url": "",
            }
        )
        for inst in im["instances"]:
            mv = inst["mask_visib"]
            area = int(np.count_nonzero(mv))
            if area == 0:
                continue
            coco["annotations"].append(
                {
                    "id": ann_id,
                    "image_id": int(im["im_id"]),
                    "category_id": int(inst["obj_id"]),
                    "iscrowd": 0,
                    "area": area,
                    "bbox": coco_bbox(inst["mask"]),
                    "segmentation": binary_mask_to_rle(mv),
                    "width": int(im["width"]),
                    "height": int(im["height"]),
                    "ignore": bool(inst["visib_fract"] < IGNORE_VISIB_FRACT),
                }
            )
            ann_id += 1
    return coco
