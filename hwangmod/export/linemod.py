"""``hwangmod export linemod``: the Linemod_preprocessed layout that EfficientPose's ``LineModGenerator``
(and DenseFusion, PVNet) read.

::

    OUT/data/NN/rgb/SSSS.png           NN = obj_id (two digits), SSSS = a running example id per folder
    OUT/data/NN/mask/SSSS.png          visible mask of the example's FIRST annotation, 0/255
    OUT/data/NN/depth/SSSS.png         the BOP depth PNG as it is (x depth_scale = mm)
    OUT/data/NN/instances/SSSS.png     every annotation's visible mask: pixel value = its index in gt.yml + 1
    OUT/data/NN/gt.yml                 {example id: [{cam_R_m2c (row-major), cam_t_m2c (mm), obj_bb, obj_id, ...}]}
    OUT/data/NN/info.yml               {example id: {cam_K, depth_scale, split, scene_id, im_id}}
    OUT/data/NN/train.txt, test.txt    example ids, split by whole scenes
    OUT/models/obj_NN.ply, models_info.yml   the BOP models (mm) and their diameter, min_x ... size_z

What the loader does, and the choices that follow from it: it lists ``data/`` and calls ``int()`` on every
folder name; it keeps ``rgb/`` files whose name without ``.png`` is in train.txt / test.txt and keys gt.yml
and info.yml by ``int(stem)``; it derives the mask path by replacing every ``rgb`` in the *whole path* with
``mask`` (so the output path must not contain "rgb" elsewhere: a warning says so); it takes the 2D box from
the mask's non-zero pixels and **only the first** annotation of its object in gt.yml. So one example is one
(image, obj_id) pair holding at least one instance with ``visib_fract >= min_visib``; its annotations are
sorted most visible first and ``mask/`` shows only that first one, so the box the loader derives belongs to
the pose it reads. Further instances of that obj_id in the image are in gt.yml and ``instances/`` for
loaders that read them; EfficientPose trains on the first only (the count is returned as ``multi``). RGB is
written as PNG (the loader's default extension, shared by the mask path; a JPEG source is decoded once per
image and encoded at zlib level 1); ``link`` links the depth images and the models. ``obj_bb`` is BOP's
``bbox_visib`` ``[x, y, w, h]``. YAML is written by hand (no PyYAML needed to export).
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import images, jsonio
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.errors import FormatError
from hwangmod.export import common
from hwangmod.export.masks import VisibleMasks

OWNED = ("data", "models")
INFO_KEYS = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")


def obj_folder(obj_id: int) -> str:
    return f"{int(obj_id):02d}"


def model_file(obj_id: int) -> str:
    return f"obj_{int(obj_id):02d}.ply"


def _gt_entry(inst: common.Instance, rec: common.ImageRecord) -> list[tuple[str, object]]:
    return [("cam_R_m2c", np.asarray(inst.gt["cam_R_m2c"], float).ravel()),
            ("cam_t_m2c", np.asarray(inst.gt["cam_t_m2c"], float).ravel()),
            ("obj_bb", [int(v) for v in inst.info["bbox_visib"]]),
            ("obj_id", inst.obj_id), ("gt_id", inst.gt_id), ("visib_fract", inst.visib_fract)]


def _yaml_gt(examples: dict[int, list]) -> str:
    out = []
    for ex in sorted(examples):
        out.append(f"{ex}:")
        for entry in examples[ex]:
            for k, (key, v) in enumerate(entry):
                out.append(f"{'- ' if k == 0 else '  '}{key}: {common.yaml_value(v)}")
    return "\n".join(out) + "\n"


def _yaml_map(records: dict[int, list]) -> str:
    out = []
    for ex in sorted(records):
        out.append(f"{ex}:")
        out.extend(f"  {key}: {common.yaml_value(v)}" for key, v in records[ex])
    return "\n".join(out) + "\n"


def _png_rgb(src: Path) -> bytes:
    """The rgb file as PNG bytes: as it is when it is a PNG, else decoded and encoded (zlib level 1)."""
    data = src.read_bytes()
    if src.suffix == ".png":
        return data
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FormatError("not a readable image (truncated or wrong format)", src)
    ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return buf.tobytes()


def _write_example(d: Path, stem: str, rec: common.ImageRecord, insts, vm: VisibleMasks, rgb_png: bytes,
                   link: bool) -> None:
    (d / "rgb" / f"{stem}.png").write_bytes(rgb_png)
    depth = rec.layout.depth(rec.im_id)
    if depth.exists():
        common.place(depth, d / "depth" / f"{stem}.png", link)
    ids = None
    for k, inst in enumerate(insts):
        m = vm.full(rec.im_id, inst)
        if ids is None:
            ids = np.zeros(m.shape, np.uint8)
            images.save_mask(d / "mask" / f"{stem}.png", m)
        ids[m] = k + 1
    (d / "instances" / f"{stem}.png").write_bytes(images.encode_png_gray(ids))


def export_linemod(dataset, out, splits=None, min_visib: float = 0.1, test: float = 0.2, seed: int = 0,
                   link: bool = False, force: bool = False) -> dict:
    """Write the Linemod_preprocessed layout; returns {obj folder: {"train", "test", "multi"}} counts."""
    src = common.Source(dataset, splits, need_masks=True)
    parts = common.assign_parts(src.scenes, test, seed)
    out = common.prepare_out(out, OWNED, force, src.dl.root)
    if "rgb" in str(out.resolve()):
        warnings.warn(f"{out}: the path contains 'rgb'; EfficientPose's LineModGenerator replaces every 'rgb' "
                      "in an image path to find its mask, so it will not find them", stacklevel=2)
    info_all = jsonio.load_models_info(src.dl.models_info())
    obj_ids = sorted(info_all)
    gt = defaultdict(dict)
    info = defaultdict(dict)
    lists = defaultdict(lambda: {"train": [], "test": []})
    multi = defaultdict(int)
    n_per_obj = src.count_images()
    width = max(4, len(str(max(n_per_obj - 1, 0))))
    bar = common.progress(n_per_obj, "linemod")
    for split, sid in src.scenes:
        part = "train" if parts[(split, sid)] == common.TRAIN else "test"
        recs = src.images(split, sid)
        vm = VisibleMasks(recs[0].scene) if recs else None
        for rec in recs:
            by_obj = defaultdict(list)
            for inst in rec.instances(min_visib):
                by_obj[inst.obj_id].append(inst)
            rgb_png = _png_rgb(rec.rgb) if by_obj else b""
            for obj, insts in sorted(by_obj.items()):
                insts.sort(key=lambda i: (-i.visib_fract, i.gt_id))
                d = out / "data" / obj_folder(obj)
                ex = len(gt[obj])
                stem = f"{ex:0{width}d}"
                for sub in ("rgb", "mask", "depth", "instances"):
                    (d / sub).mkdir(parents=True, exist_ok=True)
                _write_example(d, stem, rec, insts, vm, rgb_png, link)
                gt[obj][ex] = [_gt_entry(i, rec) for i in insts]
                info[obj][ex] = [("cam_K", np.asarray(rec.camera["cam_K"], float).ravel()),
                                 ("depth_scale", float(rec.camera["depth_scale"])),
                                 ("split", split), ("scene_id", rec.scene_id), ("im_id", rec.im_id)]
                lists[obj][part].append(stem)
                multi[obj] += len(insts) > 1
            bar.update(1)
    bar.close()
    counts = {}
    for obj in sorted(gt):
        d = out / "data" / obj_folder(obj)
        write_text_atomic(d / "gt.yml", _yaml_gt(gt[obj]))
        write_text_atomic(d / "info.yml", _yaml_map(info[obj]))
        for part in ("train", "test"):
            write_text_atomic(d / f"{part}.txt", "".join(s + "\n" for s in lists[obj][part]))
        counts[obj_folder(obj)] = {"train": len(lists[obj]["train"]), "test": len(lists[obj]["test"]),
                                   "multi": multi[obj]}
    (out / "models").mkdir(exist_ok=True)
    for obj in obj_ids:
        common.place(src.dl.model(obj), out / "models" / model_file(obj), link)
    write_text_atomic(out / "models" / "models_info.yml",
                      _yaml_map({o: [(k, float(info_all[o][k])) for k in INFO_KEYS] for o in obj_ids}))
    src.warn()
    return counts
