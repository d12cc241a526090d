"""A bpy-free render engine: the CPU rasteriser gives exact depth and instance passes, RGB is flat shaded.

Use it for label-only previews, quick sampler checks and tests on machines without Blender
(``[render] engine = "raster"`` in a job spec). Its masks, depth and poses follow exactly the same
conventions as Cycles' (pixel centres, planar depth in mm, index ids of :mod:`hwangmod.scene.spec`); only the
RGB image is a simple Lambertian shading of the mesh colours under a headlight, with no background dome.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core.raster import rasterize
from hwangmod.render.exr import srgb8_to_linear
from hwangmod.scene.index_pass import OCCLUDER_ID0, fruit_index
from hwangmod.scene.spec import Passes, SceneSpec, View, posed_meshes

SKY_RGB = np.array([150, 180, 210], np.uint8)
KIND_RGB = {k: np.array(c, float) for k, c in {  # flat colour per occluder kind
    "leaf": (40, 90, 30), "branch": (40, 90, 30), "tree_leaves": (40, 90, 30), "neighbour_leaves": (45, 85, 35),
    "tree_wood": (100, 82, 62), "neighbour_wood": (100, 82, 62), "ground": (110, 92, 68)}.items()}


class RasterEngine:
    """An :class:`hwangmod.scene.spec.Engine`: ``build(spec, assets)``, then ``render_view(view)`` per view
    -> :class:`~hwangmod.scene.spec.Passes`, ``close()``. Reports no device ("") and no label render (its
    labels are the pixel-centre raster itself)."""

    device = ""
    label_seconds = 0.0

    def __init__(self, render_cfg: dict):
        self.cfg = render_cfg

    def build(self, spec: SceneSpec, assets) -> None:
        self.spec, self.assets = spec, assets

    def _colours(self, n_fruit: int, n_occ: int) -> dict[int, np.ndarray]:
        out = {}
        for i, f in enumerate(self.spec["fruits"]):
            m = self.assets.models[f["obj_id"]].mesh
            c = m.colors.mean(0) if m.colors is not None else (np.array([230, 120, 20]) if f["obj_id"] == 1 else
                                                              np.array([90, 150, 40]))
            out[fruit_index(i)] = np.asarray(c, float) * f.get("appearance", {}).get("value_scale", 1.0)
        for j, o in enumerate(self.spec["occluders"][:n_occ]):
            out[OCCLUDER_ID0 + j] = KIND_RGB.get(o["kind"], KIND_RGB["leaf"])
        return out

    def close(self) -> None:
        self.spec = self.assets = None

    def render_view(self, view: View) -> Passes:
        im = self.spec["image"]
        K, W, H = np.asarray(im["K"], float), im["width"], im["height"]
        meshes, ids = posed_meshes(self.spec["fruits"], self.spec["occluders"], self.assets,
                                   np.asarray(view["R_w2c"], float), np.asarray(view["t_w2c"], float))
        depth, index = rasterize(K, W, H, meshes, ids)
        rgb = np.empty((H, W, 3), np.uint8)
        rgb[:] = SKY_RGB
        colours = self._colours(len(self.spec["fruits"]), len(self.spec["occluders"]))
        shade = _headlight(depth, K)
        for mid, c in colours.items():
            sel = index == mid
            if sel.any():
                rgb[sel] = np.clip(c[None, :] * shade[sel][:, None], 0, 255).astype(np.uint8)
        return {"rgb": rgb, "rgb_linear": srgb8_to_linear(rgb), "depth_mm": depth, "index": index}


def _headlight(depth: np.ndarray, K) -> np.ndarray:
    """cos(angle between the surface normal estimated from depth gradients and the view ray), in 0.3..1."""
    gy, gx = np.gradient(depth)
    fx, fy = K[0, 0], K[1, 1]
    z = np.maximum(depth, 1e-6)
    n = np.stack([-gx * fx / z, -gy * fy / z, np.ones_like(depth)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return 0.3 + 0.7 * np.clip(n[..., 2], 0, 1)
