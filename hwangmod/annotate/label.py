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

:class:`Labeller` is the one implementation: ``annotate add`` and the browser UI (``annotate ui``,
:mod:`hwangmod.annotate.session`) both solve and write through it. Each labelled image's source file name
and pairs are kept in the scene's scene_labels.json (hwangmod's own file), so a label can be reloaded and
edited; a re-labelled image keeps its im_id.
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
from hwangmod.core.errors import FormatError, HwangmodError
from hwangmod.core.geometry import project_cam

RENDERED_DEPTH_SCALE = 0.1
IMAGES_PER_SCENE = 1000  # BOP's 6-digit im_ids stay below this per scene folder


def parse_instances(d, where) -> list[dict]:
    """POINTS.json content -> [{"obj_id": int, "model": (N,3) mm, "pixel": (N,2) px}]; FormatError at ``where``."""
    inst = d.get("instances") if isinstance(d, dict) else None
    if not isinstance(inst, list) or not inst:
        raise FormatError("expected {\"instances\": [{\"obj_id\": .., \"pairs\": [...]}, ...]}", where)
    out = []
    for k, e in enumerate(inst):
        try:
            obj = e["obj_id"]
            if isinstance(obj, bool) or not isinstance(obj, (int, float)) or obj != int(obj):
                raise ValueError
            pairs = e["pairs"]
            if not isinstance(pairs, list):
                raise TypeError
            model = np.array([p["model"] for p in pairs], float).reshape(len(pairs), 3)
            pix = np.array([p["pixel"] for p in pairs], float).reshape(len(pairs), 2)
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"instance {k}: needs an integer obj_id and pairs of {{model: [x,y,z], pixel: [u,v]}}",
                              where) from None
        out.append({"obj_id": int(obj), "model": model, "pixel": pix})
    return out


def load_points(path) -> list[dict]:
    return parse_instances(jsonio.load_json(path), Path(path))


class Labeller:
    """A split to label real images into, with the camera (K, distortion, size) and the models' info.

    The one implementation of ``annotate add``: the command and the browser UI (:mod:`hwangmod.annotate.ui`)
    both call :meth:`solve` and :meth:`write`. Pixels given to it are in the original (distorted) image.
    """

    def __init__(self, dataset, split: str, camera_json, models=None, calibration=None):
        self.dataset, self.split, self.camera_json = Path(dataset), split, Path(camera_json)
        self.dl = layout.DatasetLayout(self.dataset)
        self.K, self.dist, self.W, self.H = load_calibration(camera_json, calibration)
        self.undistorts = bool(np.any(self.dist != 0))
        dl = self.dl
        models_dir = Path(models) if models else (dl.models_dir() if dl.models_info().exists() else None)
        if models_dir is None or not (models_dir / layout.MODELS_INFO).exists():
            raise HwangmodError(f"no models: pass --models (a folder with {layout.MODELS_INFO})", models_dir or dataset)
        self.models_dir = models_dir
        self.info = jsonio.load_models_info(models_dir / layout.MODELS_INFO)
        self._meshes: dict = {}

    def meshes(self, obj_ids) -> dict:
        """{obj_id: MeshData} (mm, model frame), read once."""
        need = sorted(set(obj_ids) - set(self._meshes))
        if need:
            self._meshes.update(load_models(self.models_dir, need, toolkit_types=True)[1])
        return {o: self._meshes[o] for o in obj_ids}

    def class_map(self):
        """(ClassMap of the models, whether it is the models folder's own): --models may carry a classes.json,
        else the dataset's (or the default) holds."""
        own = (self.models_dir / layout.CLASSES_JSON).exists()
        return load_classes(self.models_dir if own else self.dl.root, sorted(self.info)), own

    def undistort_pixels(self, pix) -> np.ndarray:
        """Original-image pixels (N,2) -> pixels of the undistorted image (the BOP files' pinhole K)."""
        pix = np.asarray(pix, float).reshape(-1, 2)
        if not self.undistorts or len(pix) == 0:
            return pix
        return cv2.undistortPoints(pix.reshape(-1, 1, 2), self.K, self.dist, P=self.K).reshape(-1, 2)

    def distort_pixels(self, pix) -> np.ndarray:
        """Undistorted-image pixels (N,2) -> where they lie in the original image (overlays on the photo)."""
        pix = np.asarray(pix, float).reshape(-1, 2)
        if not self.undistorts or len(pix) == 0:
            return pix
        xy = (pix - self.K[:2, 2]) / [self.K[0, 0], self.K[1, 1]]
        pts = np.hstack([xy, np.ones((len(xy), 1))])
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def solve(self, inst, method: str = "sqpnp", where="") -> list:
        """[(obj_id, :class:`~hwangmod.annotate.pnp.PnPResult`)] per instance of :func:`parse_instances`;
        a refusal is a HwangmodError naming ``where`` and the instance."""
        out = []
        for k, e in enumerate(inst):
            if e["obj_id"] not in self.info:
                raise HwangmodError(f"instance {k}: obj_id {e['obj_id']} is not in {self.models_dir / layout.MODELS_INFO}",
                                    where or None)
            res = solve_pose(e["model"], self.undistort_pixels(e["pixel"]), self.K, method, where=f"{where} instance {k}".strip())
            out.append((e["obj_id"], res))
        return out

    def load_image(self, image) -> np.ndarray:
        """The photo as RGB (H,W,3), undistorted; refused when its size differs from the camera's."""
        rgb = images.load_rgb(image)
        if (rgb.shape[1], rgb.shape[0]) != (self.W, self.H):
            raise HwangmodError(f"image is {rgb.shape[1]}x{rgb.shape[0]} but the camera is {self.W}x{self.H}", image)
        return cv2.undistort(rgb, self.K, self.dist, None, self.K) if self.undistorts else rgb

    def next_slot(self) -> tuple[int, int]:
        """(scene_id, im_id) for a new image: after the split's last image, in a new scene when it is full."""
        ids = self.dl.scene_ids(self.split)
        sid = ids[-1] if ids else 0
        sl = self.dl.scene(self.split, sid)
        im = max(jsonio.load_scene_gt(sl.scene_gt), default=-1) + 1 if sl.scene_gt.exists() else 0
        return (sid + 1, 0) if im >= IMAGES_PER_SCENE else (sid, im)

    def write(self, image, inst, solved, scene_id: int = 0, im_id=None, depth=None, method: str = "sqpnp") -> dict:
        """Annotate the image at the solved poses and write it into ``<split>/<scene_id>`` as ``im_id`` (None:
        appended; an existing id is replaced, its surplus masks removed). Images and masks are written
        first, then the scene JSON, COCO, valid poses and the split summary, each file atomically."""
        K, W, H, dl = self.K, self.W, self.H, self.dl
        rgb = self.load_image(image)
        poses = [(o, r.R, r.t) for o, r in solved]
        meshes = self.meshes(sorted({p[0] for p in poses}))
        depth_r, index = label_poses(K, W, H, poses, meshes)
        if depth is not None:
            ds = jsonio.load_camera(self.camera_json)["depth_scale"]
            d = images.load_depth_raw(depth)
            if d.shape != (H, W):
                raise HwangmodError(f"depth is {d.shape[1]}x{d.shape[0]} but the camera is {W}x{H}", depth)
            if self.undistorts:
                mx, my = cv2.initUndistortRectifyMap(K, self.dist, None, K, (W, H), cv2.CV_32FC1)
                d = cv2.remap(d, mx, my, cv2.INTER_NEAREST)
            depth_mm, depth_scale = d.astype(np.float64) * ds, ds
        else:
            depth_mm, depth_scale = depth_r, RENDERED_DEPTH_SCALE
        sl = dl.scene(self.split, scene_id)
        cams = jsonio.load_scene_camera(sl.scene_camera) if sl.scene_camera.exists() else {}
        sgt = jsonio.load_scene_gt(sl.scene_gt) if sl.scene_gt.exists() else {}
        sinfo = jsonio.load_scene_gt_info(sl.scene_gt_info) if sl.scene_gt_info.exists() else {}
        im_id = max(sgt, default=-1) + 1 if im_id is None else int(im_id)
        if im_id >= IMAGES_PER_SCENE:
            raise HwangmodError(f"scene holds {IMAGES_PER_SCENE} images: use another --scene", sl.dir)
        instances = annotate_image(K, W, H, poses, meshes, index, depth_mm)
        write_image(sl, im_id, rgb, depth_mm, depth_scale, instances)
        for g in range(len(instances), len(sgt.get(im_id, []))):  # a re-labelled image with fewer fruit
            for p in (sl.mask(im_id, g), sl.mask_visib(im_id, g)):
                p.unlink(missing_ok=True)
        cams[im_id] = {"cam_K": K, "depth_scale": depth_scale}
        sgt[im_id], sinfo[im_id] = [i.gt for i in instances], [i.info for i in instances]
        jsonio.save_scene_camera(sl.scene_camera, cams)
        jsonio.save_scene_gt(sl.scene_gt, sgt)
        jsonio.save_scene_gt_info(sl.scene_gt_info, sinfo)
        records = load_scene_labels(sl)
        records[im_id] = {"image": Path(image).name, "method": method, "instances": points_json(inst)["instances"]}
        jsonio.save_json(sl.scene_labels, records)
        obj_ids, own_map = self.class_map()  # a ClassMap: valid poses per class
        if own_map and not dl.classes.exists():
            shutil.copyfile(self.models_dir / layout.CLASSES_JSON, dl.classes)
        rebuild_scene_files(sl, dataset_name(self.dataset, "real"), obj_ids, W, H)
        if not dl.camera.exists():
            jsonio.save_camera(dl.camera, W, H, K, depth_scale)
        for kind in layout.MODEL_KINDS:  # models/ from --models, models_eval/ from its sibling folder
            src = self.models_dir if kind == layout.MODELS else layout.eval_models_beside(self.models_dir)
            dst = dl.models_dir(kind)
            if src.is_dir() and not dst.exists() and src.resolve() != dst.resolve():
                shutil.copytree(src, dst)
        write_split_files(self.dataset, self.split, obj_ids)
        return {"scene_id": scene_id, "im_id": im_id, "undistorted": self.undistorts,
                "instances": [{"obj_id": o, "rms_px": r.rms_px, "max_px": float(r.errors_px.max()), "points": len(r.errors_px)}
                              for o, r in solved]}


def add_image(dataset, split: str, image, camera_json, points_json, scene_id: int = 0, models=None,
              depth=None, method: str = "sqpnp") -> dict:
    """``annotate add``: solve POINTS.json's pairs and append the image to ``<split>/<scene_id>``."""
    lab = Labeller(dataset, split, camera_json, models)
    lab.load_image(image)  # its size is checked before any pose is solved
    inst = load_points(points_json)
    return lab.write(image, inst, lab.solve(inst, method, where=str(points_json)), scene_id, None, depth, method)


def load_scene_labels(sl) -> dict:
    """{im_id: {"image": source file name, "method", "instances": POINTS.json's list}} of a scene ({} if none)."""
    return jsonio.load_json(sl.scene_labels, keys_to_int=True) if sl.scene_labels.exists() else {}


def find_labels(dl, split: str) -> dict:
    """{source image name: (scene_id, im_id, record)} over the split's labelled images (the latest wins)."""
    out = {}
    for sid in dl.scene_ids(split):
        for im, rec in sorted(load_scene_labels(dl.scene(split, sid)).items()):
            out[rec["image"]] = (sid, im, rec)
    return out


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


def points_json(instances) -> dict:
    """POINTS.json content from [(obj_id, model_pts (N,3), pixels (N,2))] or :func:`parse_instances` dicts."""
    rows = [(e["obj_id"], e["model"], e["pixel"]) if isinstance(e, dict) else e for e in instances]
    return {"instances": [{"obj_id": int(o), "pairs": [{"model": list(map(float, m)), "pixel": list(map(float, p))}
                                                       for m, p in zip(M, X)]} for o, M, X in rows]}


def dump_points(path, instances) -> None:
    """Write POINTS.json (tests, tools)."""
    Path(path).write_text(json.dumps(points_json(instances), indent=1))
