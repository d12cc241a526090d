"""View checks shared by every layout: does a camera see a fruit, and is nothing at its lens?

Units: mm, world frame Z up; views are OpenCV world->camera extrinsics ``{"R_w2c", "t_w2c"}``; intrinsics
in pixels with OpenCV pixel centres. The visibility check rasterises the scene (fruit and occluders, exact
meshes) at 1/:data:`VISIBILITY_DOWNSCALE` of the image size and counts each fruit's visible pixels.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.geometry import camera_centre, project_cam, scale_intrinsics, transform
from hwangmod.core.raster import rasterize
from hwangmod.scene.spec import SamplingInputs, posed_meshes

VISIBILITY_DOWNSCALE = 4  # the visible-fruit check renders at 1/4 of the image size (1/16 of the pixels)
LENS_CLEARANCE_MM = 60.0  # no surface closer than this to a camera centre
LENS_SPHERE_SLACK_MM = 20.0  # occluders whose bounding sphere is this close to the eye are tested per vertex


def small_camera(inputs: SamplingInputs, factor: int = VISIBILITY_DOWNSCALE):
    """K, width, height of the image downscaled by ``factor`` (pixel centres kept: u' = (u + 0.5) / f - 0.5)."""
    K = scale_intrinsics(inputs.K, 1.0 / factor, 1.0 / factor)
    return K, max(1, inputs.width // factor), max(1, inputs.height // factor)


def visible_fruit_px(view, fruits, occluders, assets, K, w, h) -> int:
    """The most pixels any one fruit shows in the view (image ``K``, ``w`` x ``h``), rasterising only the
    occluder triangles that can hide a fruit: in front of the farthest fruit point and inside the image
    (both culls are exact for the fruit pixels: a culled triangle covers no pixel a fruit could win)."""
    meshes, ids = posed_meshes(fruits, occluders, assets, view["R_w2c"], view["t_w2c"])
    n = len(fruits)
    z_far = max(m[0][:, 2].max() for m in meshes[:n])
    culled = meshes[:n]
    for v, f in meshes[n:]:
        z = v[:, 2]
        front = z > 1e-6  # the rasteriser skips any triangle with a vertex at or behind the lens
        uv = np.zeros((len(v), 2))
        uv[front] = project_cam(K, v[front])[0]
        code = ((uv[:, 0] < 0) * 1 | (uv[:, 0] > w - 1) * 2 | (uv[:, 1] < 0) * 4 | (uv[:, 1] > h - 1) * 8
                | (z >= z_far) * 16).astype(np.int8)
        out = (code[f[:, 0]] & code[f[:, 1]] & code[f[:, 2]]) != 0  # all three beyond one image edge / too far
        keep = ~out & front[f[:, 0]] & front[f[:, 1]] & front[f[:, 2]]
        culled.append((v, f[keep]))
    _, idx = rasterize(K, w, h, culled, ids)
    counts = np.bincount(idx.ravel(), minlength=n + 1)[1 : n + 1]
    return int(counts.max()) if counts.size else 0


def clear_of_lens(view, fruits, occluders, assets, min_mm: float = LENS_CLEARANCE_MM) -> bool:
    """No object surface closer than min_mm to the camera centre (and nothing behind the lens plane)."""
    eye = camera_centre(view)
    for f in fruits:
        if exact.norm(f["t"] - eye) < assets.models[f["obj_id"]].radius + min_mm:
            return False
    for o in occluders:
        m = assets.occluder_shape(o)
        if exact.norm(o["t"] - eye) < m.radius * o["scale"] + LENS_SPHERE_SLACK_MM:
            pts = transform(o["R"], o["t"], m.mesh.vertices * o["scale"])
            if exact.norm(pts - eye, axis=1).min() < min_mm:
                return False
    return True


def view_ok(view, cam: dict, small, fruits, occluders, assets) -> bool:
    """The test every sampled view must pass: some fruit shows at least ``cam["min_visible_px"]`` pixels
    (at least 1) at full size, estimated on ``small`` = :func:`small_camera`, and nothing is at the lens."""
    K, w, h = small
    return (visible_fruit_px(view, fruits, occluders, assets, K, w, h) * VISIBILITY_DOWNSCALE**2
            >= max(cam["min_visible_px"], 1) and clear_of_lens(view, fruits, occluders, assets))
