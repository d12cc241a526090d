"""``hwangmod export webdataset``: each split as tar shards of ``shard_size`` samples (one sample per image),
written with the standard library's tarfile in the WebDataset naming convention that
:mod:`hwangmod.export.webdataset_reader` defines (and reads back as BopDataset items).

Every file is stored as its bytes in the dataset (no re-encoding), so a sample decodes to exactly the
pixels BopDataset reads; the JSON member holds the image's scene_camera, scene_gt and scene_gt_info
entries (mm, OpenCV camera frame) and the class index of each instance. A shard is written under a
temporary name and renamed when complete.
"""

from __future__ import annotations

import itertools
import json
import tarfile

import numpy as np

from hwangmod.core.atomic import atomic_path, write_text_atomic
from hwangmod.core.errors import HwangmodError
from hwangmod.export import common
from hwangmod.export import webdataset_reader as shards


def _plain(v):
    """JSON-ready: arrays to (flat, row-major) lists, numpy scalars to Python numbers."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.ravel().tolist()]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def sample_members(rec: common.ImageRecord, src: common.Source) -> list[tuple[str, bytes]]:
    """(member name, bytes) of one image's sample, in the order of :func:`shards.member_names`."""
    sl, im = rec.layout, rec.im_id
    gts, infos = rec.scene.gt[im], rec.scene.gt_info[im]
    depth = sl.depth(im)
    names = shards.member_names(rec.key, rec.rgb.suffix.lstrip("."), range(len(gts)), depth.exists())
    labels = {"split": rec.split, "scene_id": rec.scene_id, "im_id": im, "camera": _plain(rec.camera),
              "gt": _plain(gts), "gt_info": _plain(infos), "classes": [src.class_index(g["obj_id"]) for g in gts]}
    out = []
    for field, name in names.items():
        if field == shards.RGB:
            data = rec.rgb.read_bytes()
        elif field == shards.DEPTH:
            data = depth.read_bytes()
        elif field == shards.LABELS:
            data = json.dumps(labels, sort_keys=True).encode()
        else:
            kind, g = field.split(".")
            path = sl.mask(im, int(g)) if kind == shards.MASK else sl.mask_visib(im, int(g))
            data = path.read_bytes()
        out.append((name, data))
    return out


def export_webdataset(dataset, out, splits=None, shard_size: int = 1000, force: bool = False) -> dict:
    """Write ``<split>-NNNNNN.tar`` shards and shards.json into ``out``; returns {split: samples}."""
    if shard_size < 1:
        raise HwangmodError(f"--shard-size must be at least 1, got {shard_size}")
    src = common.Source(dataset, splits, need_masks=True)
    out = common.prepare_out(out, (shards.INDEX,), force, src.dl.root)
    if force:
        for p in out.glob("*.tar"):
            if any(p.name.startswith(f"{s}-") for s in src.splits):
                p.unlink()
    index = []
    bar = common.progress(None, "webdataset")
    for split in src.splits:
        recs = (rec for s, sid in src.scenes if s == split for rec in src.images(s, sid))
        for k in itertools.count():
            chunk = list(itertools.islice(recs, shard_size))
            if not chunk:
                break
            name = shards.shard_name(split, k)
            with atomic_path(out / name) as tmp, tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tf:
                for rec in chunk:
                    for member, data in sample_members(rec, src):
                        tf.addfile(*shards.tar_member(member, data))
                    bar.update(1)
            index.append({"name": name, "split": split, "samples": len(chunk)})
    bar.close()
    write_text_atomic(out / shards.INDEX, json.dumps({"shards": index}, indent=1) + "\n")
    src.warn()
    return {s: sum(e["samples"] for e in index if e["split"] == s) for s in src.splits}
