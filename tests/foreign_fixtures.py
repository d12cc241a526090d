"""Small BOP datasets in the shapes other tools write (no network, no Blender): tests/test_foreign_datasets.py.

* :func:`blenderproc_dataset` — what BlenderProc's ``write_bop`` leaves (blenderproc/python/writer/
  BopWriterUtility.py, main branch): ``camera.json`` with its 7 keys, ``train_pbr/<chunk>/`` folders holding
  the frames of several ``write_bop`` calls (one physical scene each, image ids continuing in the chunk),
  ``scene_camera.json`` with ``cam_R_w2c`` / ``cam_t_w2c`` (``save_world2cam``; chunk 1 written without
  them), JPEG rgb, 16-bit depth (``depth_scale`` 1.0), masks from the toolkit's depth test (delta 15 mm,
  distance images) rendered the way pyrender samples pixels (centres at +0.5, so half a pixel off
  OpenCV's), gt_info by the toolkit's rules on a 3W x 3H canvas, ``scene_gt_coco.json`` written by a plain
  ``json.dump`` on one line; no models_eval/, no classes.json, no hwangmod files. Three models: two
  spheres (obj 1, 2) and a box, obj 3, that no citrus class names. Objects 1 and 2 touch, so their
  mask_visib share a few edge pixels.
* :func:`lmo_dataset` — the shape of BOP's LM-O test split as downloaded: ``test/000002/`` with
  scene_camera (cam_K, depth_scale only), scene_gt, scene_gt_info and PNG rgb, but no depth/, mask/,
  mask_visib/ or scene_gt_coco; 15 models, models_eval/ holding resampled meshes with a models_info.json
  copied from models/; ``test_targets_bop19.json``; cam_R_m2c written with 8 significant digits, a few of
  them off a rotation at the 1e-2 level (det up to ~1.014), and gt_info computed from those matrices as
  the toolkit's renderer used them.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import jsonio
from hwangmod.bop.ply import MeshData, write_bop_ply
from hwangmod.bop.targets import targets_bop19
from hwangmod.core.geometry import look_at, rot_about, transform
from hwangmod.core.raster import rasterize
from hwangmod.mesh.info import model_info

W, H = 160, 120
K = np.array([[150.0, 0.0, 79.5], [0.0, 150.0, 59.5], [0.0, 0.0, 1.0]])
DELTA_MM = 15.0
BACKGROUND_MM = 700.0
NO_BOX = [-1, -1, -1, -1]


def sphere(r: float, n: int = 14) -> MeshData:
    """A closed UV sphere of radius ``r`` mm (outward winding)."""
    th = np.linspace(0, np.pi, n + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    v = [[0, 0, r]] + [[r * np.sin(t) * np.cos(p), r * np.sin(t) * np.sin(p), r * np.cos(t)] for t in th for p in ph]
    v.append([0, 0, -r])
    m, f = 2 * n, []
    for j in range(m):
        f.append([0, 1 + j, 1 + (j + 1) % m])
    for i in range(len(th) - 1):
        for j in range(m):
            a, b = 1 + i * m + j, 1 + i * m + (j + 1) % m
            f += [[a, a + m, b], [b, a + m, b + m]]
    last = len(v) - 1
    for j in range(m):
        a, b = 1 + (len(th) - 1) * m + j, 1 + (len(th) - 1) * m + (j + 1) % m
        f.append([a, last, b])
    return MeshData(np.array(v, float), np.array(f, np.int64))


def box(sx: float, sy: float, sz: float) -> MeshData:
    """A closed box centred at the origin (outward winding)."""
    v = np.array([[x, y, z] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2) for z in (-sz / 2, sz / 2)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads]
    return MeshData(v, np.array(f, np.int64))


def write_models(folder: Path, meshes: dict[int, MeshData], info: dict | None = None) -> dict:
    """obj_XXXXXX.ply files and models_info.json (from the vertices, or ``info`` as given)."""
    folder.mkdir(parents=True, exist_ok=True)
    for o, m in meshes.items():
        write_bop_ply(folder / f"obj_{o:06d}.ply", m)
    info = info or {o: model_info(np.asarray(m.vertices, np.float32).astype(float)) for o, m in meshes.items()}
    jsonio.save_models_info(folder / "models_info.json", info)
    return info


def _render(meshes, poses, Kr, w, h):
    """Per instance, planar depth (mm, 0 empty) of the model alone, rasterised with ``Kr``."""
    return [rasterize(Kr, w, h, [(transform(R, t, np.asarray(meshes[o].vertices, float)), meshes[o].faces)])[0]
            for o, R, t in poses]


def _toolkit_box(mask, dx=0, dy=0):
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return list(NO_BOX)
    return [int(xs.min() - dx), int(ys.min() - dy), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def _dist(depth, Kc):
    xs = (np.arange(depth.shape[1]) - Kc[0, 2]) / Kc[0, 0]
    ys = (np.arange(depth.shape[0]) - Kc[1, 2]) / Kc[1, 1]
    return depth * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)


def annotate(meshes, poses, K=K):
    """The toolkit's annotation of one view: (scene depth mm, [(mask, mask_visib, gt_info)]). Models are
    rendered as pyrender samples pixels (u = i + 0.5: K with cx, cy moved by -0.5) on the 3W x 3H canvas."""
    Kt = K.copy()
    Kt[0, 2] -= 0.5
    Kt[1, 2] -= 0.5
    Kl = Kt.copy()
    Kl[0, 2] += W
    Kl[1, 2] += H
    large = _render(meshes, poses, Kl, 3 * W, 3 * H)
    crops = [d[H:2 * H, W:2 * W] for d in large]
    scene = np.full((H, W), BACKGROUND_MM)  # the renderer's (Blender's) depth: OpenCV pixel centres
    for d in _render(meshes, poses, K, W, H):
        scene = np.where((d > 0) & (d < scene), d, scene)
    scene = np.round(scene)  # as stored (uint16, depth_scale 1 mm)
    dist_im = _dist(scene, K)
    out = []
    for big, d in zip(large, crops):
        dist_gt = _dist(d, K)
        mask = dist_gt > 0
        visib = mask & ((dist_gt - dist_im <= DELTA_MM) | (dist_im == 0))
        n_all, n_vis = int(np.count_nonzero(big)), int(np.count_nonzero(visib))
        info = {"bbox_obj": _toolkit_box(big > 0, W, H) if n_vis else list(NO_BOX),
                "bbox_visib": _toolkit_box(visib) if n_vis else list(NO_BOX),
                "px_count_all": n_all, "px_count_valid": int(np.count_nonzero(dist_im[mask] > 0)),
                "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0}
        out.append((mask, visib, info))
    return scene, out


def _rgb(scene_depth, anns):
    rng = np.random.default_rng(0)
    im = np.full((H, W, 3), 90, np.uint8)
    for k, (_, v, _) in enumerate(anns):
        im[v] = (60 + 60 * k, 200 - 40 * k, 120)
    return np.clip(im + rng.integers(0, 12, im.shape), 0, 255).astype(np.uint8)


def _png(path: Path, im) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), im)


def _coco_rle(mask) -> dict:
    flat = np.asarray(mask, bool).ravel(order="F")
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    counts = np.diff(np.concatenate([[0], change, [flat.size]])).tolist()
    if flat[0]:
        counts = [0] + counts
    return {"counts": counts, "size": list(mask.shape)}


BP_MESHES = {1: sphere(30.0), 2: sphere(25.0), 3: box(40.0, 30.0, 30.0)}


def _physical_scene(seed: int):
    """Object world poses (obj_id, R_m2w, t_m2w mm): spheres 1 and 2 touching, box 3 apart."""
    a = (-0.35, 0.45, 0.1)[seed]
    c, s = np.cos(a), np.sin(a)
    return [(1, rot_about([0, 0, 1], a), np.array([0.0, 0.0, 30.0])),
            (2, rot_about([1, 0, 0], 0.3 + a), np.array([52.0 * c, 52.0 * s, 25.0]) + [2.0, 0.0, 0.0]),
            (3, rot_about([0, 0, 1], 1.0 + a), np.array([-60.0 * c + 5, -60.0 * s - 20, 15.0]))]


def _bp_views(seed: int):
    rng = np.random.default_rng(100 + seed)
    for _ in range(2):
        eye = [rng.uniform(-40, 40), -380.0 + rng.uniform(-20, 20), 260.0 + rng.uniform(-20, 20)]
        yield look_at(eye, [0.0, 0.0, 25.0])


def blenderproc_dataset(root: Path, cameras: int = 1) -> Path:
    """A BlenderProc write_bop output (see the module docstring) at ``root``; returns it. ``cameras`` > 1:
    the images cycle through that many intrinsics (fx, fy scaled by 1 + 4 % per camera, camera.json the
    first), as a multi-camera dataset with per-image cam_K."""
    root = Path(root)
    write_models(root / "models", BP_MESHES)
    (root / "camera.json").write_text(json.dumps({"cx": K[0, 2], "cy": K[1, 2], "depth_scale": 1.0, "fx": K[0, 0],
                                                  "fy": K[1, 1], "height": H, "width": W}, sort_keys=True))
    chunks = {0: [(0, True), (1, True)], 1: [(2, False)]}  # chunk -> [(physical scene seed, save_world2cam)]
    for chunk, calls in chunks.items():
        d = root / "train_pbr" / f"{chunk:06d}"
        cams, gts, infos, coco_images, coco_anns = {}, {}, {}, [], []
        im_id = 0
        for seed, w2c in calls:
            world = _physical_scene(seed)
            for R_w2c, t_w2c in _bp_views(seed):
                poses = [(o, R_w2c @ R, R_w2c @ t + t_w2c) for o, R, t in world]
                Ki = K @ np.diag([1.0 + 0.04 * ((im_id + chunk) % cameras), 1.0 + 0.04 * ((im_id + chunk) % cameras), 1.0])
                scene, anns = annotate(BP_MESHES, poses, Ki)
                cams[im_id] = {"cam_K": Ki.ravel(), "depth_scale": 1.0}
                if w2c:
                    cams[im_id].update(cam_R_w2c=R_w2c.ravel(), cam_t_w2c=t_w2c)
                gts[im_id] = [{"cam_R_m2c": R.ravel(), "cam_t_m2c": t, "obj_id": o} for o, R, t in poses]
                infos[im_id] = [a[2] for a in anns]
                rgb = _rgb(scene, anns)
                (d / "rgb").mkdir(parents=True, exist_ok=True)
                assert cv2.imwrite(str(d / "rgb" / f"{im_id:06d}.jpg"), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
                _png(d / "depth" / f"{im_id:06d}.png", scene.astype(np.uint16))
                coco_images.append({"id": im_id, "file_name": f"rgb/{im_id:06d}.jpg", "width": W, "height": H,
                                    "date_captured": "", "license": 1, "coco_url": "", "flickr_url": ""})
                for g, ((m, v, gi), (o, _, _)) in enumerate(zip(anns, poses)):
                    _png(d / "mask" / f"{im_id:06d}_{g:06d}.png", m.astype(np.uint8) * 255)
                    _png(d / "mask_visib" / f"{im_id:06d}_{g:06d}.png", v.astype(np.uint8) * 255)
                    if v.any() and m.any():
                        ys, xs = np.nonzero(m)
                        coco_anns.append({"id": len(coco_anns) + 1, "image_id": im_id, "category_id": o, "iscrowd": 0,
                                          "area": int(v.sum()), "segmentation": _coco_rle(v), "width": W, "height": H,
                                          "ignore": bool(gi["visib_fract"] < 0.1),
                                          "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                                                   int(ys.max() - ys.min() + 1)]})
                im_id += 1
        jsonio.save_json(d / "scene_camera.json", cams)
        jsonio.save_json(d / "scene_gt.json", gts)
        jsonio.save_json(d / "scene_gt_info.json", infos)
        cats = [{"id": o, "name": str(o), "supercategory": "bp"} for o in BP_MESHES]
        with open(d / "scene_gt_coco.json", "w") as fh:
            json.dump({"info": {"description": "bp"}, "licenses": [], "categories": cats, "images": coco_images,
                       "annotations": coco_anns}, fh)
    return root


LMO_IDS = (1, 5, 6, 8, 9, 10, 11, 12)  # LM-O's annotated objects among LM's 15 models


def _lmo_meshes(n: int) -> dict[int, MeshData]:
    return {o: (sphere(14.0 + 1.5 * o, n) if o % 2 else box(20.0 + 2 * o, 24.0, 18.0 + o)) for o in range(1, 16)}


def _round8(x) -> list[float]:
    return [float(f"{v:.8g}") for v in np.asarray(x, float).ravel()]


def lmo_dataset(root: Path, n_images: int = 4) -> Path:
    """An LM-O-shaped test split (see the module docstring) at ``root``; returns it."""
    root = Path(root)
    meshes = _lmo_meshes(10)
    info = write_models(root / "models", meshes)
    resampled = {o: MeshData(m.vertices * 1.004, m.faces) for o, m in _lmo_meshes(16).items()}
    write_models(root / "models_eval", resampled, info)  # resampled meshes, models/' info copied
    jsonio.save_camera(root / "camera.json", W, H, K, 1.0)
    d = root / "test" / "000002"
    rng = np.random.default_rng(5)
    cams, gts, infos = {}, {}, {}
    for k in range(n_images):
        im_id = 3 * k + 1  # image ids need not be contiguous
        objs = rng.choice(LMO_IDS, 5, replace=False)
        poses = []
        for j, o in enumerate(objs):
            R = rot_about(rng.normal(size=3), rng.uniform(0, np.pi))
            if (k + j) % 3 == 0:  # LM-O's worst matrices are off a rotation at the 1e-2 level
                R = R @ np.diag([1.0 + 0.0045 * (j + 1), 1.0, 1.0])
            t = np.array([(j - 2) * 42.0 + rng.uniform(-3, 3), rng.uniform(-20, 20), 330.0 + 25 * j])
            poses.append((int(o), np.reshape(_round8(R), (3, 3)), np.array(_round8(t))))
        scene, anns = annotate(meshes, poses)
        cams[im_id] = {"cam_K": K.ravel(), "depth_scale": 1.0}
        gts[im_id] = [{"cam_R_m2c": R.ravel(), "cam_t_m2c": t, "obj_id": o} for o, R, t in poses]
        infos[im_id] = [a[2] for a in anns]
        _png(d / "rgb" / f"{im_id:06d}.png", _rgb(scene, anns)[..., ::-1])
    jsonio.save_json(d / "scene_camera.json", cams)
    jsonio.save_json(d / "scene_gt.json", gts)
    jsonio.save_json(d / "scene_gt_info.json", infos)
    jsonio.save_json(root / "test_targets_bop19.json", targets_bop19({2: (gts, infos)}))
    return root
