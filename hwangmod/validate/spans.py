"""The validator's own projection and scanline rasteriser: silhouette and planar depth of one mesh over a
pixel box.

:func:`to_camera` and :func:`project` are the validator's pinhole camera, written here and not taken from
:mod:`hwangmod.core.geometry` (whose ``project_cam`` the writer's rasteriser uses), so a wrong projection in
the writer moves the written masks but not the validator's re-raster (tests/test_validate.py patches the
writer's projection and expects findings).

An independent oracle for the writer's amodal masks (which come from :mod:`hwangmod.core.raster`): the same
pixel-centre convention (pixel (i, j) samples the image point (u, v) = (i, j), OpenCV; a pixel belongs
to a triangle when its centre lies inside or on an edge; triangles with a vertex at z <= near and
zero-area triangles are skipped), computed differently: each triangle is cut into horizontal spans (the
x interval where a row of pixel centres crosses it) and the spans are expanded to pixels, with the
depth from the triangle's screen-space plane of 1/z. About ten times faster than the barycentric test on
every pixel of each triangle's box; tests/test_validate.py checks that both agree pixel for pixel.

Units: vertices in the camera frame (OpenCV, any length unit, z > 0 in front), depth in that unit.
"""

from __future__ import annotations

import numpy as np


def to_camera(R, t, pts) -> np.ndarray:
    """Model-frame points (N, 3) mm to the camera frame: ``pts @ R.T + t`` (float64; OpenCV camera)."""
    return np.asarray(pts, float) @ np.asarray(R, float).T + np.asarray(t, float).reshape(1, 3)


def project(K, pc) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (N, 3) -> (uv (N, 2) px, z (N,)): ``u = (fx x + s y) / z + cx``,
    ``v = fy y / z + cy`` with K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]; pixel (i, j) is centred at
    (u, v) = (i, j) (OpenCV). Points with z <= 0 give inf / nan (callers keep z > near only)."""
    K = np.asarray(K, float)
    pc = np.asarray(pc, float)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / z
        uv = np.empty((len(pc), 2))
        uv[:, 0] = (K[0, 0] * pc[:, 0] + K[0, 1] * pc[:, 1]) * iz + K[0, 2]
        uv[:, 1] = K[1, 1] * pc[:, 1] * iz + K[1, 2]
    return uv, z


def orientation(vertices, faces) -> int:
    """+1 / -1 for a closed mesh whose faces all wind outward / inward (every edge used once in each
    direction; the sign of the enclosed volume), 0 otherwise (open, non-manifold or mixed winding)."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    if len(f) == 0:
        return 0
    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    code, rev = e[:, 0] * n + e[:, 1], e[:, 1] * n + e[:, 0]
    if len(np.unique(code)) != len(code) or not np.isin(rev, code).all():
        return 0
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return int(np.sign(vol))


def _min3(a, b, c):
    return np.minimum(np.minimum(a, b), c)


def _max3(a, b, c):
    return np.maximum(np.maximum(a, b), c)


def raster_box(uv, z, faces, width: int, height: int, near: float = 1e-6, cull: int = 0) -> np.ndarray:
    """Planar depth (height, width) float64 of the nearest surface, 0 where the mesh covers no pixel
    centre. ``uv`` (N, 2): the vertices projected into this box's pixels (:func:`project` with the principal
    point shifted by the box origin); ``z`` (N,): their camera-frame depth; ``faces``
    (M, 3) vertex indices.

    ``cull`` = :func:`orientation` of the mesh: when non-zero only camera-facing triangles are drawn
    (exact for a closed mesh, whose silhouette and nearest surface are all front faces; half the work).
    A face winding outward (right-handed normal) faces the camera when its image-space signed area,
    with v pointing down, is negative."""
    best = np.zeros(height * width)
    U, V = uv[:, 0], uv[:, 1]
    f0, f1, f2 = faces[:, 0], faces[:, 1], faces[:, 2]
    u0, u1, u2, v0, v1, v2 = U[f0], U[f1], U[f2], V[f0], V[f1], V[f2]
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    keep = (area != 0) if cull == 0 else (cull * area < 0)
    ylo, yhi = np.ceil(_min3(v0, v1, v2)), np.floor(_max3(v0, v1, v2))
    keep &= (yhi >= np.maximum(ylo, 0)) & (ylo <= height - 1)
    keep &= (np.ceil(_min3(u0, u1, u2)) <= width - 1) & (np.floor(_max3(u0, u1, u2)) >= 0)
    keep &= _min3(z[f0], z[f1], z[f2]) > near
    k = np.flatnonzero(keep)
    if k.size == 0:
        return best.reshape(height, width)
    u0, u1, u2, v0, v1, v2, area = u0[k], u1[k], u2[k], v0[k], v1[k], v2[k], area[k]
    y0 = np.maximum(ylo[k], 0).astype(np.int64)
    y1 = np.minimum(yhi[k], height - 1).astype(np.int64)
    iz0, iz1, iz2 = 1.0 / z[f0[k]], 1.0 / z[f1[k]], 1.0 / z[f2[k]]
    # screen-space plane of 1/z: iz = A u + B v + C (affine for a planar triangle under perspective)
    d1, d2 = iz1 - iz0, iz2 - iz0
    A = (d1 * (v2 - v0) - d2 * (v1 - v0)) / area
    B = ((u1 - u0) * d2 - (u2 - u0) * d1) / area
    C = iz0 - A * u0 - B * v0
    # vertices sorted by v: top (t), middle (m), bottom (b); the long edge t-b spans every row, the short
    # ones t-m (rows up to v_m) and m-b (rows below); a flat top t-m contributes its end u_m on its row
    ut, um, ub, vt, vm, vb = u0, u1, u2, v0, v1, v2
    for swap in ((0, 1), (1, 2), (0, 1)):  # a 3-element sorting network on v, vectorised
        uu, vv = [ut, um, ub], [vt, vm, vb]
        i, j = swap
        sw = vv[j] < vv[i]
        uu[i], uu[j] = np.where(sw, uu[j], uu[i]), np.where(sw, uu[i], uu[j])
        vv[i], vv[j] = np.where(sw, vv[j], vv[i]), np.where(sw, vv[i], vv[j])
        (ut, um, ub), (vt, vm, vb) = uu, vv
    with np.errstate(divide="ignore", invalid="ignore"):
        s_long = (ub - ut) / (vb - vt)  # vb > vt: a zero-area triangle was dropped
        flat_top = vm == vt
        s_top = np.where(flat_top, 0.0, (um - ut) / (vm - vt))
        s_bot = np.where(vb > vm, (ub - um) / (vb - vm), 0.0)
    u_top = np.where(flat_top, um, ut)
    # one span per (triangle, row of pixel centres): the x interval where the row crosses the triangle
    rows = y1 - y0 + 1
    tri = np.repeat(np.arange(len(rows)), rows)
    yi = np.arange(int(rows.sum())) - np.repeat(np.cumsum(rows) - rows - y0, rows)
    y = yi.astype(float)
    dy = y - vt[tri]
    x_long = ut[tri] + dy * s_long[tri]
    x_short = np.where(y <= vm[tri], u_top[tri] + dy * s_top[tri], um[tri] + (y - vm[tri]) * s_bot[tri])
    xl = np.maximum(np.ceil(np.minimum(x_long, x_short)), 0).astype(np.int64)
    xr = np.minimum(np.floor(np.maximum(x_long, x_short)), width - 1).astype(np.int64)
    n = np.maximum(xr - xl + 1, 0)
    # expand spans to pixels; the nearest surface has the largest 1/z
    span = np.repeat(np.arange(len(n)), n)
    x = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n - xl, n)
    t = tri[span]
    yy = yi[span]
    pix, iz = yy * width + x, A[t] * x + B[t] * yy + C[t]
    best[pix] = iz
    if not np.all(best[pix] >= iz):  # faces overlap (a fold, a concavity): keep the nearest
        np.maximum.at(best, pix, iz)
    hit = best > 0
    best[hit] = 1.0 / best[hit]
    return best.reshape(height, width)
