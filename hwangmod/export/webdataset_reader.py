"""WebDataset shards of a BOP split, and :class:`ShardDataset`, which reads them back as BopDataset items.

A shard is a plain POSIX tar ``<split>-<index:06d>.tar``; a sample is the run of consecutive members that
share a key (the name up to the first dot), the key being ``<split>_<scene_id:06d>_<im_id:06d>``::

    KEY.rgb.jpg (or .rgb.png)        the dataset's rgb file, bytes as they are
    KEY.depth.png                    16-bit depth PNG (x depth_scale = mm), when the scene has depth
    KEY.mask.GGGGGG.png              amodal mask of gt_id GGGGGG (0/255), one per GT instance
    KEY.mask_visib.GGGGGG.png        visible mask of gt_id GGGGGG
    KEY.json                         {"split", "scene_id", "im_id", "camera": scene_camera entry,
                                      "gt": [scene_gt entries], "gt_info": [scene_gt_info entries],
                                      "classes": [paper class index per GT]}

``shards.json`` beside the shards lists them with their sample counts. Members carry mtime 0, uid/gid 0 and
mode 0644, so the same dataset gives the same bytes. :class:`ShardDataset` applies BopDataset's filters
and item builder (:func:`hwangmod.data.build_item`), so both give equal items, sample for sample;
:meth:`ShardDataset.torch` wraps it as a ``torch.utils.data.IterableDataset`` (needs hwangmod[train]) that
divides the shards among DataLoader workers.
"""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop.images import decode
from hwangmod.core.errors import FormatError, HwangmodError
from hwangmod.data import build_item, class_filter, is_empty, keep_instances, resize_rgb, to_torch

INDEX = "shards.json"
RGB, DEPTH, MASK, MASK_VISIB, LABELS = "rgb", "depth", "mask", "mask_visib", "json"


def shard_name(split: str, index: int) -> str:
    return f"{split}-{int(index):06d}.tar"


def member_names(key: str, rgb_ext: str, gt_ids, depth: bool = True) -> dict[str, str]:
    """{field: member name} of one sample (``rgb_ext`` without its dot)."""
    names = {RGB: f"{key}.{RGB}.{rgb_ext}"}
    if depth:
        names[DEPTH] = f"{key}.{DEPTH}.png"
    for g in gt_ids:
        names[f"{MASK}.{g:06d}"] = f"{key}.{MASK}.{g:06d}.png"
        names[f"{MASK_VISIB}.{g:06d}"] = f"{key}.{MASK_VISIB}.{g:06d}.png"
    names[LABELS] = f"{key}.{LABELS}"
    return names


def tar_member(name: str, data: bytes) -> tuple[tarfile.TarInfo, io.BytesIO]:
    """A reproducible tar member (mtime 0, root owner, 0644)."""
    ti = tarfile.TarInfo(name)
    ti.size, ti.mtime, ti.mode, ti.uid, ti.gid, ti.uname, ti.gname = len(data), 0, 0o644, 0, 0, "", ""
    return ti, io.BytesIO(data)


def iter_samples(path):
    """Yield (key, {field: bytes}) per sample of one tar, fields named as after the key's first dot."""
    path = Path(path)
    key, fields = None, {}
    try:
        with tarfile.open(path, "r:") as tf:
            for m in tf:
                if not m.isfile():
                    continue
                k, _, field = m.name.rpartition("/")[2].partition(".")
                if k != key:
                    if key is not None:
                        yield key, fields
                    key, fields = k, {}
                fields[field] = tf.extractfile(m).read()
    except (tarfile.TarError, OSError) as exc:
        raise FormatError(f"not a readable tar shard ({exc})", path) from None
    if key is not None:
        yield key, fields


def _decode(buf: bytes, flags, what: str, key: str):
    try:
        return decode(buf, flags)
    except FormatError as exc:
        raise FormatError(f"sample {key}: {what} is {exc.message}") from None


class ShardDataset:
    """Items of one split's shards, equal to ``BopDataset(root, split, ...)``'s in order.

    ``shards``: the export folder (every ``<split>-*.tar`` listed in shards.json) or a list of tar paths.
    ``size``, ``min_visib_fract``, ``classes``, ``masks``, ``skip_empty`` as for BopDataset."""

    def __init__(self, shards, split: str | None = None, size=None, min_visib_fract: float = 0.0, classes=None,
                 masks: bool = False, skip_empty: bool = False):
        if isinstance(shards, (str, Path)) and Path(shards).is_dir():
            idx = Path(shards) / INDEX
            if not idx.exists():
                raise HwangmodError(f"no {INDEX} here: not a hwangmod webdataset export", shards)
            doc = json.loads(idx.read_text())
            self.paths = [Path(shards) / s["name"] for s in doc["shards"] if split is None or s["split"] == split]
            self.length = sum(s["samples"] for s in doc["shards"] if split is None or s["split"] == split)
        else:
            self.paths = [Path(p) for p in ([shards] if isinstance(shards, (str, Path)) else shards)]
            self.length = None
        if not self.paths:
            raise HwangmodError(f"no shard of split {split!r}", shards)
        self.size, self.min_visib_fract, self.masks, self.skip_empty = size, min_visib_fract, masks, skip_empty
        self.classes = class_filter(classes)

    def item(self, key: str, fields: dict[str, bytes]) -> dict | None:
        """The BopDataset item of one sample, or None when ``skip_empty`` drops it."""
        try:
            lab = json.loads(fields[LABELS])
            rgb_field = next(f for f in fields if f.startswith(RGB + "."))
        except (KeyError, StopIteration, ValueError):
            raise FormatError(f"sample {key} lacks its rgb or json member") from None
        keep = keep_instances(lab["gt"], lab["gt_info"], self.min_visib_fract, self.classes)
        if self.skip_empty and is_empty(lab["gt_info"], keep):
            return None
        full = cv2.cvtColor(_decode(fields[rgb_field], cv2.IMREAD_COLOR, "rgb", key), cv2.COLOR_BGR2RGB)
        rgb = resize_rgb(full, self.size)
        masks = None
        if self.masks:
            masks = []
            for g in keep:
                pair = []
                for kind in (MASK, MASK_VISIB):
                    buf = fields.get(f"{kind}.{g:06d}.png")
                    if buf is None:
                        raise FormatError(f"sample {key} lacks {kind}.{g:06d}.png")
                    pair.append(_decode(buf, cv2.IMREAD_UNCHANGED, kind, key) > 0)
                masks.append(tuple(pair))
        cam = dict(lab["camera"])
        cam["cam_K"] = np.asarray(cam["cam_K"], float).reshape(3, 3)
        gts = []
        for g in keep:
            e = dict(lab["gt"][g])
            e["cam_R_m2c"] = np.asarray(e["cam_R_m2c"], float).reshape(3, 3)
            e["cam_t_m2c"] = np.asarray(e["cam_t_m2c"], float).reshape(3)
            gts.append(e)
        return build_item(rgb, (full.shape[1], full.shape[0]), self.size, cam, gts, [lab["gt_info"][g] for g in keep],
                          keep, int(lab["scene_id"]), int(lab["im_id"]), masks)

    def __iter__(self):
        for p in self.paths:
            for key, fields in iter_samples(p):
                it = self.item(key, fields)
                if it is not None:
                    yield it

    def __len__(self) -> int:
        if self.length is None:
            raise TypeError("length is known only for an export folder (its shards.json)")
        return self.length

    def torch(self, tensors: bool = True):
        """This dataset as a ``torch.utils.data.IterableDataset``; with DataLoader workers each worker reads
        every n-th shard. ``tensors``: items through :func:`hwangmod.data.to_torch`."""
        from hwangmod.core.errors import require

        torch = require("torch", "train")
        outer = self

        class _Iterable(torch.utils.data.IterableDataset):
            def __iter__(self):
                info = torch.utils.data.get_worker_info()
                paths = outer.paths if info is None else outer.paths[info.id :: info.num_workers]
                for p in paths:
                    for key, fields in iter_samples(p):
                        it = outer.item(key, fields)
                        if it is not None:
                            yield to_torch(it) if tensors else it

        return _Iterable()


def decode_depth(buf: bytes) -> np.ndarray:
    """A sample's depth member as the stored uint16 image (x depth_scale = mm)."""
    im = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_UNCHANGED)
    if im is None or im.dtype != np.uint16:
        raise FormatError("depth member is not a 16-bit PNG")
    return im

