"""Write BOP files from already-computed annotations: image files, a scene folder, the split-level files.

Only writing: the annotations (masks, gt_info) come from :mod:`hwangmod.annotate.masks`, the images from
a renderer or a camera. Units as in the files: mm, OpenCV camera frame, depth in mm (stored as uint16 x
depth_scale), masks bool (H, W). Every argument is explicit (no job spec): callers (farm/runner.py,
annotate/label.py, compose.py, farm/merge.py) pass what they know.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hwangmod.bop import coco as coco_mod
from hwangmod.bop import images, jsonio, layout, targets, valid_poses
from hwangmod.core.atomic import copy_atomic


@dataclass
class Instance:
    """One annotated instance (gt_id = its position in the image's list).

    ``R``/``t``: model-to-camera pose (3x3, mm); ``mask``: the in-image amodal mask; ``mask_visib``: the
    visible mask (both bool (H, W)); ``info``: the scene_gt_info entry; ``ripeness``: the fruit's ripeness
    index 0..1 (scene_gt's extra key ``"ripeness"``; None: not written, e.g. a labelled real image).
    """

    obj_id: int
    R: np.ndarray
    t: np.ndarray
    mask: np.ndarray
    mask_visib: np.ndarray
    info: dict
    ripeness: float | None = None

    @property
    def gt(self) -> dict:
        """The scene_gt entry."""
        g = {"obj_id": self.obj_id, "cam_R_m2c": self.R, "cam_t_m2c": self.t}
        if self.ripeness is not None:
            g["ripeness"] = float(self.ripeness)
        return g


@dataclass
class View:
    """One image of a scene: RGB (H,W,3) uint8, depth (H,W) mm (0 = invalid), its instances, the world
    extrinsics (``R_w2c``, ``t_w2c`` mm; None for images without a world frame), optional noisy depth and
    an optional JPEG quality for the rgb file (None: the writer's default, 95)."""

    rgb: np.ndarray
    depth_mm: np.ndarray
    instances: list[Instance]
    R_w2c: np.ndarray | None = None
    t_w2c: np.ndarray | None = None
    depth_noisy_mm: np.ndarray | None = None
    jpeg_quality: int | None = None


def dataset_name(root, default: str) -> str:
    """The COCO 'dataset' name of a dataset folder: its name without '_' and '-' (``default`` if empty)."""
    return Path(root).name.replace("_", "").replace("-", "") or default


def write_image(sl: layout.SceneLayout, im_id: int, rgb, depth_mm, depth_scale: float, instances,
                depth_noisy_mm=None, jpeg_quality=None) -> None:
    """rgb/, depth/ (+ depth_noisy/), mask/ and mask_visib/ files of one image (depth clipped, not wrapped;
    ``jpeg_quality`` for a JPEG rgb file, None = the default)."""
    images.save_rgb(sl.rgb(im_id), rgb, jpeg_quality)
    images.save_depth(sl.depth(im_id), depth_mm, depth_scale, warn=False)
    if depth_noisy_mm is not None:
        images.save_depth(sl.depth(im_id, noisy=True), depth_noisy_mm, depth_scale, warn=False)
    for gt_id, inst in enumerate(instances):
        images.save_mask(sl.mask(im_id, gt_id), inst.mask)
        images.save_mask(sl.mask_visib(im_id, gt_id), inst.mask_visib)


def coco_image(sl: layout.SceneLayout, im_id: int, width: int, height: int, instances, rgb=None) -> dict:
    """One image entry of :func:`hwangmod.bop.coco.scene_coco`; ``instances``: [(obj_id, mask, mask_visib,
    visib_fract)]; ``rgb``: the image file (default: the split's rgb path)."""
    rgb = sl.rgb(im_id) if rgb is None else Path(rgb)
    return {"im_id": im_id, "file_name": rgb.relative_to(sl.dir).as_posix(), "width": width,
            "height": height, "instances": [{"obj_id": o, "mask": m, "mask_visib": v, "visib_fract": f}
                                            for o, m, v, f in instances]}


def write_scene_derived(sl: layout.SceneLayout, dataset: str, obj_ids, scene_gt: dict, scene_info: dict,
                        coco_images: list[dict], min_visib_fract: float = 0.0) -> None:
    """scene_gt_coco.json and valid_poses.txt of a scene."""
    jsonio.save_json(sl.scene_gt_coco, coco_mod.scene_coco(dataset, sl.split, obj_ids, coco_images))
    flags = valid_poses.scene_flags(scene_gt, scene_info, obj_ids, min_visib_fract)
    valid_poses.write_valid_poses(sl.valid_poses, flags, obj_ids)


def write_scene(scene_dir, split: str, dataset: str, K, depth_scale: float, views: list[View], obj_ids,
                min_visib_fract: float = 0.0) -> tuple[dict, dict]:
    """Write every BOP file of a scene into ``scene_dir`` (a temporary folder the caller renames): images,
    masks, scene_camera/scene_gt/scene_gt_info, COCO and valid poses. Image ids are the views' order.
    -> (scene_gt, scene_gt_info) as written."""
    sl = layout.SceneLayout(scene_dir, split)
    scene_camera, scene_gt, scene_info, coco_images = {}, {}, {}, []
    for im_id, v in enumerate(views):
        scene_camera[im_id] = {"cam_K": K, "depth_scale": depth_scale, "cam_R_w2c": v.R_w2c, "cam_t_w2c": v.t_w2c}
        scene_gt[im_id] = [i.gt for i in v.instances]
        scene_info[im_id] = [i.info for i in v.instances]
        write_image(sl, im_id, v.rgb, v.depth_mm, depth_scale, v.instances, v.depth_noisy_mm, v.jpeg_quality)
        h, w = v.depth_mm.shape
        coco_images.append(coco_image(sl, im_id, w, h, [(i.obj_id, i.mask, i.mask_visib, i.info["visib_fract"])
                                                        for i in v.instances]))
    jsonio.save_scene_camera(sl.scene_camera, scene_camera)
    jsonio.save_scene_gt(sl.scene_gt, scene_gt)
    jsonio.save_scene_gt_info(sl.scene_gt_info, scene_info)
    write_scene_derived(sl, dataset, obj_ids, scene_gt, scene_info, coco_images, min_visib_fract)
    return scene_gt, scene_info


def rebuild_scene_files(sl: layout.SceneLayout, dataset: str, obj_ids, width: int, height: int) -> None:
    """scene_gt_coco.json and valid_poses.txt of a scene from its JSON files and mask PNGs (after images
    were appended or copied in)."""
    sgt = jsonio.load_scene_gt(sl.scene_gt)
    info = jsonio.load_scene_gt_info(sl.scene_gt_info)
    ims = []
    for im in sorted(sgt):
        inst = [(e["obj_id"], images.load_mask(sl.mask(im, g)), images.load_mask(sl.mask_visib(im, g)), i["visib_fract"])
                for g, (e, i) in enumerate(zip(sgt[im], info[im]))]
        ims.append(coco_image(sl, im, width, height, inst, sl.find_rgb(im)))
    write_scene_derived(sl, dataset, obj_ids, sgt, info, ims)


def copy_models(dl: layout.DatasetLayout, kind: str, src, obj_ids) -> None:
    """``src``'s PLYs of ``obj_ids`` and their models_info records into the dataset's ``kind`` folder
    (models or models_eval), every file atomically; nothing when ``src`` is not a folder."""
    src = Path(src)
    if not src.is_dir():
        return
    dst = dl.models_dir(kind)
    dst.mkdir(parents=True, exist_ok=True)
    for o in obj_ids:
        copy_atomic(src / layout.model_name(o), dst / layout.model_name(o))
    info = jsonio.load_models_info(src / layout.MODELS_INFO)
    jsonio.save_models_info(dl.models_info(kind), {o: info[o] for o in obj_ids})


def finalize_split(root, split: str, obj_ids, width: int, height: int, K, depth_scale: float, models_dirs: dict,
                   min_visib_fract: float = 0.0) -> dict:
    """Rebuild the derived files from the complete scene folders: camera.json, the model folders
    (``models_dirs``: {kind: source folder}, see :func:`copy_models`), classes.json (:func:`copy_classes`),
    then :func:`write_split_files`; ``obj_ids`` a ClassMap (or obj_ids with the default classes).
    Every file is written atomically with content that depends only on the inputs and the scene folders,
    so two shards finishing at once may both run it safely."""
    dl = layout.DatasetLayout(root)
    jsonio.save_camera(dl.camera, width, height, K, depth_scale)
    for kind, src in models_dirs.items():
        copy_models(dl, kind, src, obj_ids)
    copy_classes(dl, models_dirs.get(layout.MODELS), obj_ids)
    return write_split_files(root, split, obj_ids, min_visib_fract)


def copy_classes(dl: layout.DatasetLayout, models_src, obj_ids) -> None:
    """The job's ``<models>/classes.json``, limited to the ``obj_ids`` the dataset's models/ holds, to the
    dataset root (atomically); nothing when the models folder has none (the default map holds)."""
    from hwangmod.bop.dataset import load_classes

    if models_src and (Path(models_src) / layout.CLASSES_JSON).is_file():
        jsonio.save_json(dl.classes, load_classes(models_src).restrict(obj_ids).to_json())


def write_split_files(root, split: str, obj_ids, min_visib_fract: float = 0.0) -> dict:
    """valid_poses_summary.json of the split, and the test targets for a test split."""
    dl = layout.DatasetLayout(root)
    scenes = {}
    for sid in dl.scene_ids(split):
        sl = dl.scene(split, sid)
        scenes[sid] = (jsonio.load_scene_gt(sl.scene_gt), jsonio.load_scene_gt_info(sl.scene_gt_info))
    summary = valid_poses.split_summary(scenes, obj_ids, min_visib_fract)
    valid_poses.write_split_summary(dl.valid_poses_summary(split), summary)
    if split.startswith("test"):
        targets.write_targets(root, scenes)
    return summary
