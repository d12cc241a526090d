"""Scene layout check: every file scene_gt implies exists (rgb, depth, mask and mask_visib per instance)
and no stray look-alike files lie beside them."""

from __future__ import annotations

import os

from hwangmod.bop import layout
from hwangmod.validate.context import SceneContext

RGB, DEPTH, MASK, MASK_VISIB = layout.RGB_DIR, layout.DEPTH_DIR, layout.MASK_DIR, layout.MASK_VISIB_DIR
CHECKED = (RGB, DEPTH, MASK, MASK_VISIB)
PATTERN = {RGB: layout.IMAGE_RE, DEPTH: layout.IMAGE_RE, MASK: layout.MASK_RE, MASK_VISIB: layout.MASK_RE}


def check_files(sc: SceneContext) -> set[int]:
    """Existence of every implied file and no stray look-alikes; returns image ids whose files are complete."""
    sl, sink, gt_name = sc.sl, sc.sink, sc.sl.scene_gt.name
    listing = {}
    for kind in CHECKED:
        d = sl.image_dir(kind)
        listing[kind] = set(os.listdir(d)) if d.is_dir() else None
    complete = set(sc.im_ids)
    if listing[DEPTH] is None:
        sink.error(sl.image_dir(DEPTH), f"{DEPTH}/ folder is missing")
    expected = {kind: set() for kind in CHECKED}
    for im_id in sc.im_ids:
        names = [layout.image_name(im_id, "jpg"), layout.image_name(im_id, "png")]
        if listing[RGB] is None or not any(n in listing[RGB] for n in names):
            sink.error(sl.rgb(im_id), f"{RGB} image is missing")
            complete.discard(im_id)
        expected[RGB].update(names)
        dn = sl.depth(im_id).name
        expected[DEPTH].add(dn)
        if listing[DEPTH] is not None and dn not in listing[DEPTH]:
            sink.error(sl.depth(im_id), f"{DEPTH} image is missing")
            complete.discard(im_id)
        for gt_id in range(len(sc.gt[im_id])):
            mn = layout.mask_name(im_id, gt_id)
            for kind in (MASK, MASK_VISIB):
                expected[kind].add(mn)
                if listing[kind] is None or mn not in listing[kind]:
                    sink.error(sl.image_dir(kind) / mn, f"{kind} of gt {gt_id} is missing")
                    complete.discard(im_id)
    for kind, names in listing.items():
        for n in sorted((names or set()) - expected[kind]):
            if PATTERN[kind].match(n):
                sink.error(sl.image_dir(kind) / n, f"stray file: not referenced by {gt_name}")
    return complete
