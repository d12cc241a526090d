"""The labelling session behind ``hwangmod annotate ui``: what the browser's JSON API does, without HTTP.

One :class:`LabelSession` serves one folder of photos into one split of a dataset. Solving and saving are
:class:`hwangmod.annotate.label.Labeller`'s (the code of ``annotate add``: undistortion, SQPnP or
EPnP + RANSAC, LM refinement, the same writer), so a label saved here equals ``annotate add``'s on the
same pairs. Units: model points in mm (model frame), pixels in the *original* photo (OpenCV pixel
centres: pixel i is centred at u = i), poses model-to-camera in the OpenCV camera frame (mm).

Overlays come back in original-photo pixels (the solved silhouette and axes are drawn in the undistorted
image the BOP files hold, then moved through the distortion). The model pane is drawn here by
:mod:`hwangmod.annotate.modelview` (the rasteriser plus a position buffer to pick from).

Every bad input is a :class:`~hwangmod.core.errors.HwangmodError` (the server answers 400 with its line);
a name outside the served folder is :class:`NotFound` (404).
"""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np

from hwangmod.annotate import modelview
from hwangmod.annotate.label import Labeller, find_labels, parse_instances
from hwangmod.bop import jsonio
from hwangmod.bop.images import header_size
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import project_cam, transform
from hwangmod.core.raster import silhouette

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
AXIS_MM = 30.0  # the overlay's model axes, as ``annotate check`` draws them
METHODS = ("sqpnp", "ransac")


class NotFound(HwangmodError):
    """A path outside the served folders, or a name that is not one of them (HTTP 404)."""


class LabelSession:
    """Photos in ``images_dir`` labelled into ``dataset``/``split`` with the camera of ``camera_json``."""

    def __init__(self, dataset, split: str, images_dir, camera_json, models=None, calibration=None,
                 method: str = "sqpnp"):
        self.images_dir = Path(images_dir)
        if not self.images_dir.is_dir():
            raise HwangmodError("image folder not found", self.images_dir)
        if method not in METHODS:
            raise HwangmodError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        self.method = method
        self.lab = Labeller(dataset, split, camera_json, models, calibration)
        self.write_lock = threading.Lock()  # one save at a time: a save rewrites the scene's files
        self.views = modelview.ViewCache()

    # ------------------------------------------------------------------ images and their status

    def image_names(self) -> list[str]:
        """The photos served: files of the folder (not its subfolders) with an image suffix, sorted."""
        return sorted(p.name for p in self.images_dir.iterdir()
                      if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES)

    def image_path(self, name) -> Path:
        """The file of a served photo; any other name (``../x``, a subfolder, a missing file) is NotFound."""
        if not isinstance(name, str) or name not in self.image_names():
            raise NotFound(f"no image {name!r} in the served folder", self.images_dir)
        return self.images_dir / name

    def _skipped(self) -> set[str]:
        p = self.lab.dl.label_status(self.lab.split)
        return set(jsonio.load_json(p).get("skipped", [])) if p.exists() else set()

    def images(self) -> dict:
        """{"images": [{"name", "status": unlabelled|labelled|skipped, "scene_id", "im_id"}]}."""
        labels, skipped = find_labels(self.lab.dl, self.lab.split), self._skipped()
        out = []
        for n in self.image_names():
            e = {"name": n, "status": "labelled" if n in labels else "skipped" if n in skipped else "unlabelled"}
            if n in labels:
                e["scene_id"], e["im_id"] = labels[n][:2]
            out.append(e)
        return {"images": out}

    def set_skipped(self, body) -> dict:
        """``{"image": NAME, "skipped": true|false}``: mark (or unmark) a photo as skipped."""
        name = self._image_name(body)
        skipped = body.get("skipped", True)
        if not isinstance(skipped, bool):
            raise HwangmodError("'skipped' must be true or false")
        with self.write_lock:
            s = self._skipped()
            s = s | {name} if skipped else s - {name}
            p = self.lab.dl.label_status(self.lab.split)
            p.parent.mkdir(parents=True, exist_ok=True)
            jsonio.save_json(p, {"skipped": sorted(s)})
        return {"image": name, "skipped": skipped}

    def config(self) -> dict:
        """What the page needs once: the camera, the split and the models (obj_id, class, diameter mm)."""
        lab = self.lab
        classes = lab.class_map()[0]
        return {"dataset": str(lab.dataset), "split": lab.split, "width": lab.W, "height": lab.H,
                "K": lab.K.tolist(), "dist": lab.dist.tolist(), "method": self.method,
                "objects": [{"obj_id": o, "class": classes.name(o), "diameter": float(lab.info[o]["diameter"])}
                            for o in sorted(lab.info)]}

    # ------------------------------------------------------------------ solve, save, labels

    def _image_name(self, body) -> str:
        if not isinstance(body, dict):
            raise HwangmodError("the body must be a JSON object")
        name = body.get("image")
        if not isinstance(name, str):
            raise HwangmodError("the body needs \"image\": the photo's file name")
        if name not in self.image_names():
            raise HwangmodError(f"unknown image {name!r}: not in the served folder")
        return name

    def _parse(self, body):
        name = self._image_name(body)
        w, h = header_size(self.images_dir / name)
        if (w, h) != (self.lab.W, self.lab.H):
            raise HwangmodError(f"image is {w}x{h} but the camera is {self.lab.W}x{self.lab.H}", name)
        return name, parse_instances(body, name)

    def solve(self, body) -> dict:
        """POST /api/solve: each instance's pose, errors and overlay (original-photo pixels)."""
        name, inst = self._parse(body)
        solved = self.lab.solve(inst, self.method, where=name)
        out = []
        for e, (obj, r) in zip(inst, solved):
            out.append({"obj_id": obj, "R": r.R.tolist(), "t": r.t.tolist(), "rms_px": r.rms_px,
                        "errors_px": r.errors_px.tolist(), "overlay": self.overlay(obj, r.R, r.t, e["model"])})
        return {"image": name, "instances": out}

    def save(self, body) -> dict:
        """POST /api/save: solve and write the photo into the split as ``annotate add`` does; a photo saved
        before keeps its scene_id and im_id (its label is replaced)."""
        name, inst = self._parse(body)
        solved = self.lab.solve(inst, self.method, where=name)
        with self.write_lock:
            prev = find_labels(self.lab.dl, self.lab.split).get(name)
            sid, im = prev[:2] if prev else self.lab.next_slot()
            r = self.lab.write(self.image_path(name), inst, solved, sid, im, None, self.method)
        return {"image": name, **r}

    def labels(self, name) -> dict:
        """GET /api/labels/<name>: the saved instances (obj_id, pairs, R, t), or none for an unlabelled photo."""
        self.image_path(name)
        hit = find_labels(self.lab.dl, self.lab.split).get(name)
        if hit is None:
            return {"image": name, "status": "skipped" if name in self._skipped() else "unlabelled", "instances": []}
        sid, im, rec = hit
        sgt = jsonio.load_scene_gt(self.lab.dl.scene(self.lab.split, sid).scene_gt).get(im, [])
        inst = [{**e, "R": g["cam_R_m2c"].tolist(), "t": g["cam_t_m2c"].tolist()} for e, g in zip(rec["instances"], sgt)]
        return {"image": name, "status": "labelled", "scene_id": sid, "im_id": im, "method": rec.get("method"),
                "instances": inst}

    def overlay(self, obj_id: int, R, t, model_pts) -> dict:
        """The solved pose drawn on the photo: silhouette outlines, the axes (x, y, z of AXIS_MM) and each
        pair's reprojected model point, all in original-photo pixels."""
        lab = self.lab
        mesh = lab.meshes([obj_id])[obj_id]
        sil = silhouette(lab.K, lab.W, lab.H, transform(R, t, mesh.vertices), mesh.faces)
        cs, _ = cv2.findContours(sil.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        contours = [lab.distort_pixels(c.reshape(-1, 2)).round(2).tolist() for c in cs]
        P = np.vstack([np.zeros(3), np.eye(3) * AXIS_MM])
        uv, z = project_cam(lab.K, transform(R, t, P))
        axes = lab.distort_pixels(uv).round(2).tolist() if np.all(z > 0) else []
        pu, _ = project_cam(lab.K, transform(R, t, model_pts))
        return {"contours": contours, "axes": axes, "projected": lab.distort_pixels(pu).round(3).tolist()}

    # ------------------------------------------------------------------ the model pane

    def _obj(self, obj_id, in_path: bool = False) -> int:
        """A model's obj_id; in a URL anything but one of the models is NotFound, in a body a HwangmodError."""
        ok = isinstance(obj_id, int) and not isinstance(obj_id, bool) or isinstance(obj_id, str) and obj_id.isdigit()
        if ok and int(obj_id) in self.lab.info:
            return int(obj_id)
        if in_path:
            raise NotFound(f"no model with obj_id {obj_id!r}", self.lab.models_dir)
        raise HwangmodError(f"obj_id {obj_id!r} is not one of the models ({', '.join(map(str, sorted(self.lab.info)))})")

    def model_view(self, obj_id, params: dict) -> dict:
        """GET /api/model/<obj_id>?yaw=&pitch=&zoom=&size=: a shaded render (PNG data URL) and its camera."""
        o = self._obj(obj_id, in_path=True)
        view = modelview.View.parse(params)
        mesh = self.lab.meshes([o])[o]
        return self.views.render(o, mesh, self.lab.info[o], view).json()

    def pick(self, body) -> dict:
        """POST /api/pick ``{"obj_id", "view": {yaw, pitch, zoom, size}, "pixel": [x, y]}`` -> the model
        point (mm) under that pixel of the view, from the view's position buffer."""
        if not isinstance(body, dict):
            raise HwangmodError("the body must be a JSON object")
        o = self._obj(body.get("obj_id"))
        view = modelview.View.parse(body.get("view"))
        mesh = self.lab.meshes([o])[o]
        r = self.views.render(o, mesh, self.lab.info[o], view)
        return {"obj_id": o, **r.pick(body.get("pixel"))}

