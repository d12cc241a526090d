"""Visible masks for the exporters, read the cheap way.

A hwangmod scene's scene_gt_coco (the BOP toolkit's file) already holds every non-empty ``mask_visib`` as an
uncompressed RLE, annotation k of an image being its k-th instance with visible pixels in gt order. Decoding
only the instance's visible box from the runs (:func:`rle_crop`) is several times faster than decoding its
640×480 PNG, and a compressed RLE needs no pixels at all. An image whose COCO annotations do not
match its gt_info (count, or an area that differs from ``px_count_visib``), or a scene without the file, is
read from the mask PNGs instead, so the result is the same either way (the tests hold both to the PNGs).
"""

from __future__ import annotations

import numpy as np
from pycocotools import mask as mask_util

from hwangmod.bop import images, jsonio
from hwangmod.bop.dataset import SceneData
from hwangmod.core.errors import FormatError
from hwangmod.export.common import Instance, visible_box


def rle_crop(counts, H: int, box) -> np.ndarray:
    """The pixels inside ``box`` = (x1, y1, x2, y2) (pixel edges) of an uncompressed column-major RLE of an
    image H pixels high (odd runs are ones), as an (y2 - y1, x2 - x1) bool array.

    Works on the runs, never on the whole image: each run of ones is cut at column ends into (column, first
    row, end row) spans, which mark a difference array of the box's size."""
    x1, y1, x2, y2 = box
    h, w = y2 - y1, x2 - x1
    c = np.asarray(counts, np.int64)
    ends = np.cumsum(c)
    s, e = (ends - c)[1::2], ends[1::2]  # the runs of ones, as flat column-major [start, end)
    keep = e > s
    s, e = s[keep], e[keep]
    col_s, col_e = s // H, (e - 1) // H
    if np.any(col_e > col_s):  # a run over a column end (the mask touches the bottom and top rows)
        n = col_e - col_s + 1
        idx = np.repeat(np.arange(len(s)), n)
        col = col_s[idx] + (np.arange(len(idx)) - np.repeat(np.cumsum(n) - n, n))
        s = np.maximum(s[idx], col * H)
        e = np.minimum(e[idx], (col + 1) * H)
        col_s = col
    r0 = np.clip(s - col_s * H - y1, 0, h)
    r1 = np.clip(e - col_s * H - y1, 0, h)
    cols = col_s - x1
    ok = (cols >= 0) & (cols < w) & (r1 > r0)
    d = np.zeros((w, h + 1), np.int8)
    d[cols[ok], r0[ok]] = 1  # runs of one column are disjoint and apart: no position is marked twice
    d[cols[ok], r1[ok]] = -1
    return np.ascontiguousarray((np.cumsum(d, axis=1)[:, :h] > 0).T)


class VisibleMasks:
    """Visible masks of one scene's instances: ``crop`` (the mask inside its visible box) and ``rle``."""

    def __init__(self, sc: SceneData, use_coco: bool = True):
        self.sc = sc
        self._rle: dict[tuple[int, int], dict] = {}
        if use_coco and sc.layout.scene_gt_coco.exists():
            self._index()

    def _index(self) -> None:
        try:
            doc = jsonio.load_json(self.sc.layout.scene_gt_coco)
            by_image: dict[int, list] = {}
            for a in doc["annotations"]:
                by_image.setdefault(int(a["image_id"]), []).append(a)
        except (FormatError, KeyError, TypeError, ValueError):
            return
        for im, infos in (self.sc.gt_info or {}).items():
            visible = [g for g, i in enumerate(infos) if i["px_count_visib"] > 0]
            anns = by_image.get(im, [])
            if len(anns) != len(visible):
                continue
            ok = all(a.get("area") == infos[g]["px_count_visib"] and isinstance(a.get("segmentation"), dict)
                     for a, g in zip(anns, visible))
            if ok:
                self._rle.update({(im, g): a["segmentation"] for a, g in zip(anns, visible)})

    def _png(self, im_id: int, gt_id: int) -> np.ndarray:
        return images.load_mask(self.sc.layout.mask_visib(im_id, gt_id), strict=False)

    def crop(self, im_id: int, inst: Instance) -> tuple[np.ndarray, tuple[int, int]]:
        """(the visible mask inside its visible box, the box's top-left (x1, y1))."""
        x1, y1, x2, y2 = visible_box(inst.info)
        seg = self._rle.get((im_id, inst.gt_id))
        if seg is not None and isinstance(seg.get("counts"), list):
            return rle_crop(seg["counts"], int(seg["size"][0]), (x1, y1, x2, y2)), (x1, y1)
        return self._png(im_id, inst.gt_id)[y1:y2, x1:x2], (x1, y1)

    def full(self, im_id: int, inst: Instance) -> np.ndarray:
        """The whole visible mask (H, W) bool."""
        seg = self._rle.get((im_id, inst.gt_id))
        if seg is not None and isinstance(seg.get("counts"), list):
            return mask_util.decode(mask_util.frPyObjects(seg, *seg["size"])).view(bool)
        return self._png(im_id, inst.gt_id)

    def rle(self, im_id: int, inst: Instance) -> dict:
        """Compressed COCO RLE {"size": [H, W], "counts": str} of the visible mask."""
        seg = self._rle.get((im_id, inst.gt_id))
        if seg is not None and isinstance(seg.get("counts"), list):
            r = mask_util.frPyObjects(seg, *seg["size"])
        else:
            m = self._png(im_id, inst.gt_id)
            r = mask_util.encode(np.asfortranarray(m.view(np.uint8)))
        return {"size": [int(v) for v in r["size"]], "counts": r["counts"].decode("ascii")}
