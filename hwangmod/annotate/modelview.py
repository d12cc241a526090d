"""The model pane of ``hwangmod annotate ui``: server-side renders of a fruit model and picking from them.

A :class:`View` is an orbit camera about the model's box centre: ``yaw`` and ``pitch`` in degrees,
``zoom`` (1 = the model's diameter spans 1/1.25 of the view), ``size`` the square view's side in px.
The render is hwangmod's rasteriser (:func:`hwangmod.core.raster.rasterize`, OpenCV pixel centres: view pixel
(i, j) samples the point u = i, v = j); its planar depth is the position buffer: the pixel (i, j) with
depth z shows the camera point z K^-1 (i, j, 1), i.e. the model point R^T (X_c - t), mm, model frame,
exactly on the mesh surface. Shading: each pixel takes the colour and normal of its nearest vertex
(Lambert with a light at the camera).
"""

from __future__ import annotations

import base64
import math
import threading
from collections import OrderedDict
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import look_at, transform
from hwangmod.core.raster import rasterize

DEFAULT_VIEW = {"yaw": 30.0, "pitch": 20.0, "zoom": 1.0, "size": 384}
LIMITS = {"pitch": (-89.0, 89.0), "zoom": (0.2, 20.0), "size": (64, 1024)}
BACKGROUND = (38, 40, 46)
PEEL = (230, 150, 40)  # a model without vertex colours
FILL = 1.25  # the diameter spans size / FILL pixels at zoom 1
DISTANCE = 2.5  # the orbit radius in model diameters
CACHE = 8


@dataclass(frozen=True)
class View:
    yaw: float
    pitch: float
    zoom: float
    size: int

    @classmethod
    def parse(cls, params) -> View:
        """From query parameters or a JSON object; missing keys take :data:`DEFAULT_VIEW`; pitch, zoom
        and size are clamped to :data:`LIMITS`. A value that is not a finite number is a HwangmodError."""
        if params is None:
            params = {}
        if not isinstance(params, dict):
            raise HwangmodError("'view' must be an object {yaw, pitch, zoom, size}")
        v = {}
        for k, d in DEFAULT_VIEW.items():
            x = params.get(k, d)
            try:
                if isinstance(x, bool):
                    raise ValueError
                x = float(x)
            except (TypeError, ValueError):
                raise HwangmodError(f"view {k} must be a number, got {x!r}") from None
            if not math.isfinite(x):
                raise HwangmodError(f"view {k} must be finite, got {x!r}")
            if k in LIMITS:
                x = min(max(x, LIMITS[k][0]), LIMITS[k][1])
            v[k] = int(round(x)) if k == "size" else x
        return cls(**v)

    def camera(self, info: dict):
        """(K, R_m2c, t_m2c mm) of this view of a model with the models_info record ``info``."""
        c = np.array([info[f"min_{a}"] + info[f"size_{a}"] / 2 for a in "xyz"], float)
        diam = float(info["diameter"])
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        d = DISTANCE * diam
        eye = c + d * np.array([math.cos(p) * math.sin(y), -math.sin(p), -math.cos(p) * math.cos(y)])
        R, t = look_at(eye, c, up=(0.0, -1.0, 0.0))
        f = self.zoom * self.size * d / (FILL * diam)
        h = (self.size - 1) / 2
        return np.array([[f, 0, h], [0, f, h], [0, 0, 1.0]]), R, t


@dataclass
class Render:
    """One view: its camera, the position buffer (planar depth, mm, 0 = empty) and the PNG."""

    view: View
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    depth: np.ndarray
    png: bytes

    def json(self) -> dict:
        return {"png": "data:image/png;base64," + base64.b64encode(self.png).decode("ascii"), "K": self.K.tolist(),
                "R": self.R.tolist(), "t": self.t.tolist(), "view": asdict(self.view)}

    def pick(self, pixel) -> dict:
        """The model point (mm) under view pixel ``[x, y]`` (rounded to the nearest pixel centre)."""
        try:
            x, y = (float(a) for a in pixel)
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError
        except (TypeError, ValueError):
            raise HwangmodError(f"'pixel' must be [x, y] in view pixels, got {pixel!r}") from None
        i, j = int(round(x)), int(round(y))
        n = self.view.size
        if not (0 <= i < n and 0 <= j < n) or self.depth[j, i] <= 0:
            raise HwangmodError("no model surface under the cursor")
        z = self.depth[j, i]
        Xc = z * (np.linalg.inv(self.K) @ np.array([i, j, 1.0]))
        return {"model": (self.R.T @ (Xc - self.t)).tolist(), "pixel": [i, j]}


def render(mesh, info: dict, view: View) -> Render:
    """Rasterise ``mesh`` (model frame, mm) in ``view``."""
    K, R, t = view.camera(info)
    img, depth = shade(K, view.size, view.size, R, t, mesh)
    ok, buf = cv2.imencode(".png", img[..., ::-1])
    return Render(view, K, R, t, depth, buf.tobytes())


def shade(K, width: int, height: int, R, t, mesh, background=BACKGROUND):
    """-> (RGB (H,W,3) uint8, planar depth (H,W) mm, 0 = empty) of ``mesh`` at pose (R, t) through K:
    each pixel takes its nearest vertex's colour and normal, Lambert-lit from the camera."""
    from scipy.spatial import cKDTree

    depth, index = rasterize(K, width, height, [(transform(R, t, mesh.vertices), mesh.faces)])
    img = np.empty((height, width, 3), np.uint8)
    img[:] = background
    jj, ii = np.nonzero(index > 0)
    if ii.size:
        z = depth[jj, ii]
        rays = np.stack([(ii - K[0, 2]) / K[0, 0], (jj - K[1, 2]) / K[1, 1], np.ones_like(z)], 1)
        Xm = (rays * z[:, None] - t) @ R  # R^T (X_c - t), row-wise
        _, nearest = cKDTree(mesh.vertices).query(Xm)
        normals = mesh.normals if mesh.normals is not None else _vertex_normals(mesh)
        nc = normals[nearest] @ R.T
        nc /= np.maximum(np.linalg.norm(nc, axis=1, keepdims=True), 1e-12)
        lam = np.clip(-np.einsum("ij,ij->i", nc, rays / np.linalg.norm(rays, axis=1, keepdims=True)), 0, 1)
        col = mesh.colors[nearest].astype(float) if mesh.colors is not None else np.array(PEEL, float)
        img[jj, ii] = np.clip(col * (0.35 + 0.65 * lam)[:, None], 0, 255).astype(np.uint8)
    return img, depth


def _vertex_normals(mesh) -> np.ndarray:
    from hwangmod.bop.ply import vertex_normals

    return vertex_normals(mesh.vertices, mesh.faces)


class ViewCache:
    """The last :data:`CACHE` renders by (obj_id, view): a pick right after its view renders nothing."""

    def __init__(self):
        self._d: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def render(self, obj_id: int, mesh, info: dict, view: View) -> Render:
        key = (obj_id, view)
        with self._lock:
            if key in self._d:
                self._d.move_to_end(key)
                return self._d[key]
        r = render(mesh, info, view)
        with self._lock:
            self._d[key] = r
            while len(self._d) > CACHE:
                self._d.popitem(last=False)
        return r
