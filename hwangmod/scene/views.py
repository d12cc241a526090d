"""View checks shared by every layout: does a camera see a fruit, and is nothing at its lens?

Units: mm, world frame Z up; views are OpenCV world->camera extrinsics ``{"R_w2c", "t_w2c"}``; intrinsics
in pixels with OpenCV pixel centres. The visibility check rasterises the scene (fruit and occluders, exact
meshes) at 1/:data:`VISIBILITY_DOWNSCALE` of the image size and counts each fruit's visible pixels.

Both checks first cull by bounding spheres of runs of :data:`CHUNK_VERTS` vertices cached on each shape
(:func:`_chunks`): fruit outside the image frustum are not drawn; occluder faces (blocks of
:data:`CHUNK_FACES`, then single faces) wholly beside the pixel rectangle the drawn fruit span, behind their
farthest vertex or at the lens are never transformed; a run far from the eye is not measured for the lens
check. The culls are conservative (spheres grown by :data:`CHUNK_SLACK_MM`), what remains goes through the
per-triangle and per-vertex tests on the same numbers, and a culled triangle covers no pixel a fruit could
win, so the counts and verdicts are those of testing every triangle and vertex (tests/test_orchard_culls.py
compares them); a hedgerow's ~2.5 M triangles then cost ~0.3 CPU s a view, most of it rasterising.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact
from hwangmod.core.geometry import camera_centre, model_to_camera, project_cam, scale_intrinsics, transform
from hwangmod.core.raster import rasterize
from hwangmod.scene.spec import OCCLUDER_ID0, SamplingInputs, fruit_index

VISIBILITY_DOWNSCALE = 4  # the visible-fruit check renders at 1/4 of the image size (1/16 of the pixels)
LENS_CLEARANCE_MM = 60.0  # no surface closer than this to a camera centre
LENS_SPHERE_SLACK_MM = 20.0  # occluders whose bounding sphere is this close to the eye are tested per vertex
CHUNK_SHIFT = 8
CHUNK_VERTS = 1 << CHUNK_SHIFT  # vertices per culled run (256)
CHUNK_FACES = 64  # faces per block: a block whose vertex runs all share an out-code is dropped at once
CHUNK_SLACK_MM = 0.01  # run spheres are grown by this: far above the rounding of the culls' arithmetic
NEAR = 1e-6  # the rasteriser skips any triangle with a vertex at or behind this depth (mm)


def _chunks(shape):
    """Cached on the shape (its own frame, mm): bounding spheres of its vertices in runs of
    :data:`CHUNK_VERTS` (centres (n, 3), radii (n,)), each face's three runs (F, 3), and for each block of
    :data:`CHUNK_FACES` faces the first and last run its faces touch (B, 2)."""
    c = shape.__dict__.get("_view_chunks")
    if c is None:
        v, f = shape.mesh.vertices, shape.mesh.faces
        if len(v) == 0:
            v = np.zeros((1, 3))  # no vertex, no face: one empty run
        starts = np.arange(0, len(v), CHUNK_VERTS)
        lo, hi = np.minimum.reduceat(v, starts, axis=0), np.maximum.reduceat(v, starts, axis=0)
        frun = (f >> CHUNK_SHIFT).astype(np.int32)
        flat, bstarts = frun.reshape(-1), np.arange(0, 3 * len(f), 3 * CHUNK_FACES)
        blocks = (np.stack([np.minimum.reduceat(flat, bstarts), np.maximum.reduceat(flat, bstarts)], axis=1)
                  if len(f) else np.zeros((0, 2), np.int32))
        c = (lo + hi) / 2, exact.norm(hi - lo, axis=1) / 2 + CHUNK_SLACK_MM, frun, blocks
        shape.__dict__["_view_chunks"] = c
    return c


def _runs(mask: np.ndarray, total: int, size: int = CHUNK_VERTS) -> np.ndarray:
    """Indices 0..total-1 of the rows in the runs of ``size`` that ``mask`` keeps, ascending."""
    i = (np.flatnonzero(mask)[:, None] * size + np.arange(size)).ravel()
    return i[i < total]


def _frustum_planes(K, rect) -> np.ndarray:
    """Unit normals (4, 3) of the planes through the lens with n . p < 0 beyond an edge of the pixel
    rectangle ``rect`` = (u0, u1, v0, v1) (camera frame): u < u0, u > u1, v < v0, v > v1 for points in
    front of the lens."""
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    u0, u1, v0, v1 = rect
    n = np.array([[fx, s, cx - u0], [-fx, -s, u1 - cx], [0.0, fy, cy - v0], [0.0, -fy, v1 - cy]])
    return n / exact.norm(n, axis=1, keepdims=True)


def _codes(z, z_far, beyond) -> np.ndarray:
    """Out-codes: bits 1, 2, 4, 8 beyond an image edge (``beyond`` (N, 4) booleans), 16 at or beyond z_far."""
    return (beyond[:, 0] * 1 | beyond[:, 1] * 2 | beyond[:, 2] * 4 | beyond[:, 3] * 8 | (z >= z_far) * 16).astype(np.int8)


def _occluder_in_view(o, shape, R_w2c, t_w2c, K, rect, z_far):
    """One occluder's triangles that can hide a fruit, in the camera frame: (verts (N, 3), faces (F, 3)):
    those not wholly beyond one edge of the pixel rectangle ``rect`` (u0, u1, v0, v1) where fruit can show,
    nor at or beyond ``z_far``, nor touching the lens plane.

    Vertex runs get the out-codes their whole sphere earns (or "behind the lens"); a block of faces whose
    runs (two at most) share a code or are all behind the lens, then a face whose three runs share a code or
    with a run behind the lens, is dropped unseen, exactly as the per-vertex codes below would drop it. The
    rest is the per-triangle cull on the transformed vertices."""
    R, t = model_to_camera(R_w2c, t_w2c, o["R"], o["t"])
    f, sc = shape.mesh.faces, o["scale"]
    cen, rad, frun, blocks = _chunks(shape)
    if len(f) == 0:
        return np.zeros((0, 3)), f
    c, r = transform(R, t, cen * sc), rad * sc
    code = _codes(c[:, 2] - r, z_far, exact.mm(c, _frustum_planes(K, rect).T) < -r[:, None])
    behind = c[:, 2] + r <= NEAR
    lo, hi = blocks[:, 0], blocks[:, 1]
    gone = (hi - lo <= 1) & (((code[lo] & code[hi]) != 0) | (behind[lo] & behind[hi]))
    sel = _runs(~gone, len(f), CHUNK_FACES)
    fr = frun[sel]
    maybe = ((code[fr[:, 0]] & code[fr[:, 1]] & code[fr[:, 2]]) == 0) & ~(behind[fr[:, 0]] | behind[fr[:, 1]] | behind[fr[:, 2]])
    f = f[sel[maybe]]
    used = np.zeros(len(shape.mesh.vertices), bool)
    used[f] = True
    idx = np.flatnonzero(used)
    f = (np.cumsum(used) - 1)[f]
    v = transform(R, t, shape.mesh.vertices[idx] * sc)
    z = v[:, 2]
    front = z > NEAR
    uv = np.zeros((len(v), 2))
    uv[front] = project_cam(K, v[front])[0]
    u0, u1, v0, v1 = rect
    beyond = np.stack([uv[:, 0] < u0, uv[:, 0] > u1, uv[:, 1] < v0, uv[:, 1] > v1], axis=1)
    code = _codes(z, z_far, beyond)
    out = (code[f[:, 0]] & code[f[:, 1]] & code[f[:, 2]]) != 0  # all three beyond one edge / too far
    keep = ~out & front[f[:, 0]] & front[f[:, 1]] & front[f[:, 2]]
    return v, f[keep]


def small_camera(inputs: SamplingInputs, factor: int = VISIBILITY_DOWNSCALE):
    """K, width, height of the image downscaled by ``factor`` (pixel centres kept: u' = (u + 0.5) / f - 0.5)."""
    K = scale_intrinsics(inputs.K, 1.0 / factor, 1.0 / factor)
    return K, max(1, inputs.width // factor), max(1, inputs.height // factor)


def _fruit_in_view(fu, shape, R_w2c, t_w2c, planes):
    """A fruit's camera-frame mesh (verts, faces) if its bounding sphere reaches into the image frustum
    (``planes``, :func:`_frustum_planes`) in front of the lens, else None (then no triangle of it can
    cover a pixel)."""
    R, t = model_to_camera(R_w2c, t_w2c, fu["R"], fu["t"])
    r = shape.radius + CHUNK_SLACK_MM  # the model is centred: its vertices lie within ``radius``
    if t[2] + r <= NEAR or (exact.mm(planes, t) < -r).any():
        return None
    return transform(R, t, shape.mesh.vertices), shape.mesh.faces


def visible_fruit_px(view, fruits, occluders, assets, K, w, h) -> int:
    """The most pixels any one fruit shows in the view (image ``K``, ``w`` x ``h``), rasterising only what
    can decide a fruit pixel: the fruit whose bounding sphere reaches into the image, and the occluder
    triangles that reach into the pixel rectangle those fruit's front vertices span and come nearer than
    their farthest vertex. A culled fruit covers no pixel; a culled occluder triangle covers no pixel a
    fruit could win (it lies beside every fruit or wholly behind them), so the count is the one that
    rasterising everything gives."""
    Rv, tv = view["R_w2c"], view["t_w2c"]
    planes = _frustum_planes(K, (0.0, w - 1.0, 0.0, h - 1.0))
    n = len(fruits)
    drawn, lo, hi, z_far = [], np.full(2, np.inf), np.full(2, -np.inf), -np.inf
    for i, fu in enumerate(fruits):
        m = _fruit_in_view(fu, assets.models[fu["obj_id"]], Rv, tv, planes)
        front = m[0][:, 2] > NEAR if m is not None else None
        if m is not None and front.any():  # a fruit pixel lies inside the box of its front vertices
            uv = project_cam(K, m[0][front])[0]
            lo, hi = np.minimum(lo, uv.min(0)), np.maximum(hi, uv.max(0))
            z_far = max(z_far, float(m[0][:, 2].max()))
            drawn.append((m, fruit_index(i)))
    lo, hi = np.maximum(lo, 0.0), np.minimum(hi, [w - 1.0, h - 1.0])
    if not drawn or (lo > hi).any():
        return 0
    rect = (lo[0], hi[0], lo[1], hi[1])
    for j, o in enumerate(occluders):
        drawn.append((_occluder_in_view(o, assets.occluder_shape(o), Rv, tv, K, rect, z_far), OCCLUDER_ID0 + j))
    _, idx = rasterize(K, w, h, [d[0] for d in drawn], [d[1] for d in drawn])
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
            cen, rad = _chunks(m)[:2]
            near = exact.norm(transform(o["R"], o["t"], cen * o["scale"]) - eye, axis=1) - rad * o["scale"] < min_mm
            if not near.any():
                continue
            pts = transform(o["R"], o["t"], m.mesh.vertices[_runs(near, len(m.mesh.vertices))] * o["scale"])
            if exact.norm(pts - eye, axis=1).min() < min_mm:
                return False
    return True


def view_ok(view, cam: dict, small, fruits, occluders, assets) -> bool:
    """The test every sampled view must pass: some fruit shows at least ``cam["min_visible_px"]`` pixels
    (at least 1) at full size, estimated on ``small`` = :func:`small_camera`, and nothing is at the lens."""
    K, w, h = small
    return (visible_fruit_px(view, fruits, occluders, assets, K, w, h) * VISIBILITY_DOWNSCALE**2
            >= max(cam["min_visible_px"], 1) and clear_of_lens(view, fruits, occluders, assets))
