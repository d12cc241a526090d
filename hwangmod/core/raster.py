"""A small CPU z-buffer rasteriser (numpy): planar depth and instance ids of triangle meshes.

Pixel (i, j) samples the image point (u, v) = (i, j) exactly, the OpenCV pixel-centre convention that
Blender's camera reproduces (DESIGN.md), so a rasterised silhouette equals the renderer's index pass.
Meshes are given in the camera frame (OpenCV, any length unit, z > 0 in front). 1/z is interpolated
(affine in screen space), so depth is exact planar Z on every pixel a triangle covers. Vertices are
projected with :func:`hwangmod.core.geometry.project_cam`, so projected boxes and silhouettes agree to the bit.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core.geometry import project_cam

CHUNK = 2_000_000  # candidate (triangle, pixel) pairs per batch: bounds memory


def rasterize(K, width: int, height: int, meshes, ids=None, near: float = 1e-6):
    """Rasterise ``meshes`` = [(vertices_cam (N,3), faces (M,3)), ...].

    Returns (depth (H,W) float64, 0 where empty; index (H,W) int32, the id of the nearest mesh, 0 where
    empty). ``ids`` default to 1..len(meshes). Triangles with a vertex at z <= near are skipped.
    """
    K = np.asarray(K, float)
    ids = np.arange(1, len(meshes) + 1) if ids is None else np.asarray(ids)
    zbuf = np.full(width * height, np.inf)
    idbuf = np.zeros(width * height, np.int32)
    for (verts, faces), mid in zip(meshes, ids):
        _raster_one(K, width, height, np.asarray(verts, float), np.asarray(faces, np.int64), int(mid), near, zbuf, idbuf)
    depth = np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(height, width)
    return depth, idbuf.reshape(height, width)


def silhouette(K, width: int, height: int, verts_cam, faces, near: float = 1e-6) -> np.ndarray:
    """Boolean silhouette of one mesh (pixel centres inside any projected triangle); no depth test, so
    about twice as fast as :func:`rasterize`, with exactly the same coverage rule."""
    mask = np.zeros(width * height, bool)
    _raster_one(np.asarray(K, float), width, height, np.asarray(verts_cam, float), np.asarray(faces, np.int64),
                1, near, None, mask)
    return mask.reshape(height, width)


def _raster_one(K, W, H, v, f, mid, near, zbuf, idbuf):
    uv, z = project_cam(K, v)
    u, w = uv[:, 0], uv[:, 1]
    f = f[np.all(z[f] > near, axis=1)]
    if len(f) == 0:
        return
    tu, tv, tz = u[f], w[f], z[f]
    x0 = np.maximum(np.ceil(tu.min(1)), 0).astype(np.int64)
    x1 = np.minimum(np.floor(tu.max(1)), W - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(tv.min(1)), 0).astype(np.int64)
    y1 = np.minimum(np.floor(tv.max(1)), H - 1).astype(np.int64)
    keep = (x1 >= x0) & (y1 >= y0)
    area = (tu[:, 1] - tu[:, 0]) * (tv[:, 2] - tv[:, 0]) - (tu[:, 2] - tu[:, 0]) * (tv[:, 1] - tv[:, 0])
    keep &= area != 0
    idx = np.flatnonzero(keep)
    if idx.size == 0:
        return
    bw = x1[idx] - x0[idx] + 1
    n = bw * (y1[idx] - y0[idx] + 1)
    csum = np.cumsum(n)
    start = 0
    while start < idx.size:
        base = csum[start - 1] if start else 0
        stop = int(np.searchsorted(csum, base + CHUNK, side="right"))
        stop = max(stop, start + 1)
        _fill(idx[start:stop], n[start:stop], bw[start:stop], x0, y0, tu, tv, tz, area, W, mid, zbuf, idbuf)
        start = stop


def _fill(t, n, bw, x0, y0, tu, tv, tz, area, W, mid, zbuf, idbuf):
    rep = np.repeat(np.arange(t.size), n)
    off = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    tri = t[rep]
    px = x0[tri] + off % bw[rep]
    py = y0[tri] + off // bw[rep]
    a = tu[tri]
    b = tv[tri]
    inv = 1.0 / area[tri]
    # barycentric weights of the pixel centre (px, py)
    w0 = ((a[:, 1] - px) * (b[:, 2] - py) - (a[:, 2] - px) * (b[:, 1] - py)) * inv
    w1 = ((a[:, 2] - px) * (b[:, 0] - py) - (a[:, 0] - px) * (b[:, 2] - py)) * inv
    w2 = 1.0 - w0 - w1
    inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    if not inside.any():
        return
    if zbuf is None:  # silhouette only: idbuf is a boolean mask
        idbuf[py[inside] * W + px[inside]] = True
        return
    zt = tz[tri[inside]]
    invz = w0[inside] / zt[:, 0] + w1[inside] / zt[:, 1] + w2[inside] / zt[:, 2]
    depth = 1.0 / invz
    pix = py[inside] * W + px[inside]
    np.minimum.at(zbuf, pix, depth)
    won = depth <= zbuf[pix]
    idbuf[pix[won]] = mid
