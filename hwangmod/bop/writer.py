"""Write one rendered scene as a BOP scene folder, and the split-level files that derive from scenes.

Annotation (numpy/OpenCV, no bpy): visible masks from the renderer's instance pass (exact: a leaf touching
a fruit does not count as fruit) or, optionally, the toolkit's depth test (delta mm); amodal masks by
rasterising each fruit at its pose within a canvas padded by one image size on every side (the toolkit's
3W x 3H; only the object's projected box is rasterised), with the same pixel-centre convention as the render.
A pixel the renderer saw as the fruit is part of its silhouette, so mask_visib is a subset of mask.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hwangmod.atomic import copy_atomic
from hwangmod.bop import coco as coco_mod
from hwangmod.bop import gt_info as gti
from hwangmod.bop import images, jsonio, layout, targets, valid_poses
from hwangmod.bop.dataset import save_scene_tracks
from hwangmod.geometry import transform
from hwangmod.raster import rasterize, silhouette


def fruit_pose_in_camera(fruit: dict, view: dict):
    R_w2c, t_w2c = np.asarray(view["R_w2c"], float), np.asarray(view["t_w2c"], float)
    return R_w2c @ fruit["R"], R_w2c @ fruit["t"] + t_w2c


def amodal_canvas(K, width: int, height: int, verts_cam, faces):
    """Silhouette within the toolkit's 3W x 3H canvas, rasterised only over the object's projected box.

    Returns (mask_canvas, pad): canvas pixel (0, 0) is image pixel (-pad_x, -pad_y).
    """
    K = np.asarray(K, float)
    z = verts_cam[:, 2]
    front = z > 1e-6
    if not front.any():
        return np.zeros((1, 1), bool), (0, 0)
    u = K[0, 0] * verts_cam[front, 0] / z[front] + K[0, 1] * verts_cam[front, 1] / z[front] + K[0, 2]
    v = K[1, 1] * verts_cam[front, 1] / z[front] + K[1, 2]
    x0 = int(np.clip(np.floor(u.min()) - 1, -width, 2 * width - 1))
    x1 = int(np.clip(np.ceil(u.max()) + 1, -width, 2 * width - 1))
    y0 = int(np.clip(np.floor(v.min()) - 1, -height, 2 * height - 1))
    y1 = int(np.clip(np.ceil(v.max()) + 1, -height, 2 * height - 1))
    Kc = K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    return silhouette(Kc, x1 - x0 + 1, y1 - y0 + 1, verts_cam, faces), (-x0, -y0)


def annotate_view(spec: dict, view: dict, passes: dict, assets, annotate_cfg: dict):
    """-> (gt list, gt_info list, masks [(mask, mask_visib)]) for one view."""
    im = spec["image"]
    K, W, H = np.asarray(im["K"], float), im["width"], im["height"]
    depth = passes["depth_mm"]
    gts, infos, masks = [], [], []
    for i, f in enumerate(spec["fruits"]):
        R, t = fruit_pose_in_camera(f, view)
        m = assets.models[f["obj_id"]].mesh
        vc = transform(R, t, m.vertices)
        canvas, pad = amodal_canvas(K, W, H, vc, m.faces)
        if annotate_cfg.get("visibility", "instance") == "depth_test":
            dgt, _ = rasterize(K, W, H, [(vc, m.faces)])
            visib = gti.visib_mask_depth_test(depth, dgt, K, annotate_cfg.get("delta_mm", 15.0))
        else:
            visib = passes["index"] == i + 1
        gts.append({"obj_id": f["obj_id"], "cam_R_m2c": R, "cam_t_m2c": t})
        infos.append(gti.calc_gt_info(canvas, pad, visib, depth))
        masks.append((gti.image_silhouette(canvas, pad, visib), visib))
    return gts, infos, masks


def write_scene(scene_dir, split: str, dataset: str, spec: dict, views_passes, assets, job) -> tuple[dict, dict]:
    """Write every file of a scene into ``scene_dir`` (a temporary folder the caller renames)."""
    from hwangmod.scene.spec import save_spec

    sl = layout.SceneLayout(scene_dir, split)
    im = spec["image"]
    ds = job.render["depth_scale"]
    scene_camera, scene_gt, scene_info, coco_images = {}, {}, {}, []
    for im_id, (view, passes) in enumerate(zip(spec["views"], views_passes)):
        gts, infos, masks = annotate_view(spec, view, passes, assets, job.annotate)
        scene_camera[im_id] = {"cam_K": im["K"], "depth_scale": ds, "cam_R_w2c": view["R_w2c"], "cam_t_w2c": view["t_w2c"]}
        scene_gt[im_id], scene_info[im_id] = gts, infos
        images.save_rgb(sl.rgb(im_id), passes["rgb"])
        images.save_depth(sl.depth(im_id), passes["depth_mm"], ds, warn=False)
        if "depth_noisy_mm" in passes:
            images.save_depth(sl.depth(im_id, noisy=True), passes["depth_noisy_mm"], ds, warn=False)
        for gt_id, (mask, visib) in enumerate(masks):
            images.save_mask(sl.mask(im_id, gt_id), mask)
            images.save_mask(sl.mask_visib(im_id, gt_id), visib)
        coco_images.append({
            "im_id": im_id, "file_name": f"rgb/{sl.rgb(im_id).name}", "width": im["width"], "height": im["height"],
            "instances": [{"obj_id": g["obj_id"], "mask": m, "mask_visib": v, "visib_fract": inf["visib_fract"]}
                          for g, (m, v), inf in zip(gts, masks, infos)],
        })
    obj_ids = sorted(assets.models)
    jsonio.save_scene_camera(sl.scene_camera, scene_camera)
    jsonio.save_scene_gt(sl.scene_gt, scene_gt)
    jsonio.save_scene_gt_info(sl.scene_gt_info, scene_info)
    jsonio.save_json(sl.scene_gt_coco, coco_mod.scene_coco(dataset, split, obj_ids, coco_images))
    flags = valid_poses.scene_flags(scene_gt, scene_info, obj_ids, job.annotate["min_visib_fract"])
    valid_poses.write_valid_poses(sl.valid_poses, flags, obj_ids)
    save_spec(sl.scene_spec, spec)
    if spec.get("sequence"):
        save_scene_tracks(sl, spec["sequence"]["trajectory"], scene_gt, [f["obj_id"] for f in spec["fruits"]])
    return scene_gt, scene_info


def finalize_split(root, split: str, job, obj_ids) -> dict:
    """Rebuild the derived files from the complete scene folders: camera.json, models/ + models_eval/,
    then :func:`write_split_files`. Every file is written atomically with content that depends only on
    the scene folders, so two shards finishing at once may both run it safely."""
    dl = layout.DatasetLayout(root)
    K = job.K()
    jsonio.save_camera(dl.camera, job.render["width"], job.render["height"], K, job.render["depth_scale"])
    for kind, src in (("models", job.job["models"]), ("models_eval", job.job["models_eval"])):
        src = Path(src)
        if src.is_dir():
            dst = dl.models_dir(kind)
            dst.mkdir(parents=True, exist_ok=True)
            for o in obj_ids:
                copy_atomic(src / layout.model_name(o), dst / layout.model_name(o))
            info = jsonio.load_models_info(src / layout.MODELS_INFO)
            jsonio.save_models_info(dl.models_info(kind), {o: info[o] for o in obj_ids})
    return write_split_files(root, split, obj_ids, job.annotate["min_visib_fract"])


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
