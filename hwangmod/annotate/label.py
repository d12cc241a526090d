"""``hwangmod annotate add`` / ``check``: real images into a BOP split, labelled by solvePnP poses.

POINTS.json (pixels in the original, distorted image; model points in mm in the model's frame)::

    {"instances": [{"obj_id": 1, "pairs": [{"model": [x, y, z], "pixel": [u, v]}, ...]}, ...]}

``add`` undistorts the image (and its pixels) with the calibration, solves each fruit's pose
(:mod:`hwangmod.annotate.pnp`), rasterises the annotated fruit at their poses (their instance pass: visible
masks resolved between them by depth order) and annotates the image with the renderer's annotator
(:func:`hwangmod.annotate.masks.annotate_image`: same rasteriser, 3W x 3H canvas and gt_info rules), then
appends it to ``<split>/<scene>`` with scene_camera, scene_gt, scene_gt_info, masks, COCO and valid poses
rebuilt for the scene (:mod:`hwangmod.bop.writer`), then the split summary. Depth: the sensor's 16-bit depth PNG (``--depth``, in units of
camera.json's depth_scale), or else the rendered depth of the annotated fruit (0 elsewhere).
Only annotated fruit are known: leaves in a real image are not masked out of mask_visib.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from hwangmod.annotate.calibrate import load_calibration
from hwangmod.annotate.masks import annotate_image, label_poses
from hwangmod.annotate.pnp import solve_pose
from hwangmod.bop import images, jsonio, layout
from hwangmod.bop.dataset import load_classes, load_models
from hwangmod.bop.writer import dataset_name, rebuild_scene_files, write_image, write_split_files
from hwangmod.errors import FormatError, HwangmodError
from hwangmod.geometry import project_cam

RENDERED_DEPTH_SCALE = 0.1


def load_points(path) -> list[dict]:
    path = Path(path)
    d = jsonio.load_json(path)
    inst = d.get("instances") if isinstance(d, dict) else None
    if not isinstance(inst, list) or not inst:
        raise FormatError("expected {\"instances\": [{\"obj_id\": .., \"pairs\": [...]}, ...]}", path)
    out = []
    for k, e in enumerate(inst):
        try:
            obj = int(e["obj_id"])
            model = np.array([p["model"] for p in e["pairs"]], float).reshape(-1, 3)
            pix = np.array([p["pixel"] for p in e["pairs"]], float).reshape(-1, 2)
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"instance {k}: needs obj_id and pairs of {{model: [x,y,z], pixel: [u,v]}}", path) from None
        out.append({"obj_id": obj, "model": model, "pixel": pix})
    return out


def add_image(dataset, split: str, image, camera_json, points_json, scene_id: int = 0, models=None,
              depth=None, method: str = "sqpnp") -> dict:
    dataset = Path(dataset)
    dl = layout.DatasetLayout(dataset)
    K, dist, W, H = load_calibration(camera_json)
    rgb = images.load_rgb(image)
    if (rgb.shape[1], rgb.shape[0]) != (W, H):
        raise HwangmodError(f"image is {rgb.shape[1]}x{rgb.shape[0]} but the camera is {W}x{H}", image)
    inst = load_points(points_json)
    models_dir = Path(models) if models else (dl.models_dir() if dl.models_info().exists() else None)
    if models_dir is None or not (models_dir / layout.MODELS_INFO).exists():
        raise HwangmodError(f"no models: pass --models (a folder with {layout.MODELS_INFO})", models_dir or dataset)
    info = jsonio.load_models_info(models_dir / layout.MODELS_INFO)
    undist = np.any(dist != 0)
    if undist:
        rgb = cv2.undistort(rgb, K, dist, None, K)
    poses, reports = [], []
    for k, e in enumerate(inst):
        if e["obj_id"] not in info:
            raise HwangmodError(f"instance {k}: obj_id {e['obj_id']} is not in {models_dir / layout.MODELS_INFO}", points_json)
        pix = e["pixel"]
        if undist:
            pix = cv2.undistortPoints(pix.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)
        res = solve_pose(e["model"], pix, K, method, where=f"{points_json} instance {k}")
        poses.append((e["obj_id"], res.R, res.t))
        reports.append({"obj_id": e["obj_id"], "rms_px": res.rms_px, "max_px": float(res.errors_px.max()),
                        "points": len(pix)})
    _, meshes = load_models(models_dir, sorted({p[0] for p in poses}), toolkit_types=True)
    depth_r, index = label_poses(K, W, H, poses, meshes)
    if depth is not None:
        ds = jsonio.load_camera(camera_json)["depth_scale"]
        d = images.load_depth_raw(depth)
        if d.shape != (H, W):
            raise HwangmodError(f"depth is {d.shape[1]}x{d.shape[0]} but the camera is {W}x{H}", depth)
        if undist:
            mx, my = cv2.initUndistortRectifyMap(K, dist, None, K, (W, H), cv2.CV_32FC1)
            d = cv2.remap(d, mx, my, cv2.INTER_NEAREST)
        depth_mm, depth_scale = d.astype(np.float64) * ds, ds
    else:
        depth_mm, depth_scale = depth_r, RENDERED_DEPTH_SCALE
    # the image joins scene `scene_id` of the split
    sl = dl.scene(split, scene_id)
    cams = jsonio.load_scene_camera(sl.scene_camera) if sl.scene_camera.exists() else {}
    sgt = jsonio.load_scene_gt(sl.scene_gt) if sl.scene_gt.exists() else {}
    sinfo = jsonio.load_scene_gt_info(sl.scene_gt_info) if sl.scene_gt_info.exists() else {}
    im_id = max(sgt, default=-1) + 1
    if im_id >= 1000:
        raise HwangmodError("scene holds 1000 images: use another --scene", sl.dir)
    instances = annotate_image(K, W, H, poses, meshes, index, depth_mm)
    write_image(sl, im_id, rgb, depth_mm, depth_scale, instances)
    cams[im_id] = {"cam_K": K, "depth_scale": depth_scale}
    sgt[im_id], sinfo[im_id] = [i.gt for i in instances], [i.info for i in instances]
    jsonio.save_scene_camera(sl.scene_camera, cams)
    jsonio.save_scene_gt(sl.scene_gt, sgt)
    jsonio.save_scene_gt_info(sl.scene_gt_info, sinfo)
    own_map = (models_dir / layout.CLASSES_JSON).exists()  # --models carries a class map, else the dataset's
    obj_ids = load_classes(models_dir if own_map else dl.root, sorted(info))  # a ClassMap: valid poses per class
    if own_map and not dl.classes.exists():
        shutil.copyfile(models_dir / layout.CLASSES_JSON, dl.classes)
    rebuild_scene_files(sl, dataset_name(dataset, "real"), obj_ids, W, H)
    if not dl.camera.exists():
        jsonio.save_camera(dl.camera, W, H, K, depth_scale)
    for kind in layout.MODEL_KINDS:  # models/ from --models, models_eval/ from its sibling folder
        src = models_dir if kind == layout.MODELS else layout.eval_models_beside(models_dir)
        dst = dl.models_dir(kind)
        if src.is_dir() and not dst.exists() and src.resolve() != dst.resolve():
            shutil.copytree(src, dst)
    write_split_files(dataset, split, obj_ids)
    return {"scene_id": scene_id, "im_id": im_id, "instances": reports, "undistorted": bool(undist)}


def check_overlays(dataset, split: str, out_dir, axis_mm: float = 30.0) -> list[Path]:
    """PNG per image: each fruit's amodal outline in its class colour and its model axes (x red, y green, z blue)."""
    dataset, out = Path(dataset), Path(out_dir)
    dl = layout.DatasetLayout(dataset)
    dl.require_split(split)
    out.mkdir(parents=True, exist_ok=True)
    colours = {1: (255, 140, 0), 2: (80, 220, 60)}
    written = []
    for sid in dl.scene_ids(split):
        sl = dl.scene(split, sid)
        cams, sgt = jsonio.load_scene_camera(sl.scene_camera), jsonio.load_scene_gt(sl.scene_gt)
        for im in sorted(sgt):
            rgb = images.load_rgb(sl.find_rgb(im)).copy()
            K = cams[im]["cam_K"]
            for g, e in enumerate(sgt[im]):
                m = images.load_mask(sl.mask(im, g)).astype(np.uint8)
                cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
                cv2.drawContours(rgb, cs, -1, colours.get(e["obj_id"], (255, 255, 255)), 1)
                P = np.vstack([np.zeros(3), np.eye(3) * axis_mm]) @ e["cam_R_m2c"].T + e["cam_t_m2c"]
                uv, z = project_cam(K, P)
                if np.all(z > 0):
                    o = tuple(int(round(x)) for x in uv[0])
                    for k, c in enumerate(((255, 0, 0), (0, 255, 0), (0, 0, 255))):
                        cv2.line(rgb, o, tuple(int(round(x)) for x in uv[k + 1]), c, 1, cv2.LINE_AA)
            p = out / f"{sid:06d}_{im:06d}.png"
            cv2.imwrite(str(p), rgb[..., ::-1])
            written.append(p)
    return written


def dump_points(path, instances) -> None:
    """Write POINTS.json from [(obj_id, model_pts (N,3), pixels (N,2))] (tests, tools)."""
    Path(path).write_text(json.dumps({"instances": [
        {"obj_id": int(o), "pairs": [{"model": list(map(float, m)), "pixel": list(map(float, p))} for m, p in zip(M, X)]}
        for o, M, X in instances]}, indent=1))
