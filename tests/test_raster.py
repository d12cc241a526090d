"""The CPU rasteriser against analytic geometry, and the bbox-local amodal canvas against the 3W x 3H one."""

import numpy as np
import pytest
import trimesh

from hwangmod.annotate.masks import amodal_canvas
from hwangmod.bop import gt_info as gti
from hwangmod.core.geometry import intrinsics
from hwangmod.core.raster import rasterize


def _sphere(r, c, sub=5):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    return np.asarray(s.vertices) + c, np.asarray(s.faces)


@pytest.mark.slow  # trimesh ray casting over 62,400 pixels
def test_sphere_silhouette_and_depth_match_ray_casting():
    K = intrinsics(615.0, 615.0, 319.5, 239.5)
    v, f = _sphere(35.0, [20.0, -10.0, 300.0])
    d, idx = rasterize(K, 640, 480, [(v, f)])
    hit = trimesh.Trimesh(v, f).ray.intersects_any  # independent: trimesh ray casting at pixel centres
    uu, vv = np.meshgrid(np.arange(200, 460), np.arange(120, 360))
    dirs = np.stack([(uu - 319.5) / 615, (vv - 239.5) / 615, np.ones(uu.shape)], -1).reshape(-1, 3)
    rays = hit(np.zeros_like(dirs), dirs).reshape(uu.shape)
    sub = d[120:360, 200:460] > 0
    assert (rays != sub).sum() <= 4  # ties on triangle edges only
    # planar depth of the faceted sphere stays within its sagitta of the true sphere
    z = d[d > 0]
    assert z.min() > 300 - 35 - 1e-6 and z.max() < 300 + 1


def test_nearest_surface_wins_and_ids():
    K = intrinsics(100.0, 100.0, 31.5, 23.5)
    a = _sphere(10.0, [0, 0, 200.0], 3)
    b = _sphere(10.0, [5, 0, 150.0], 3)
    d, idx = rasterize(K, 64, 48, [a, b], ids=[7, 9])
    assert set(np.unique(idx)) == {0, 7, 9}
    assert idx[23, 35] == 9 and d[23, 35] < 150  # the nearer sphere hides the farther one
    assert (idx == 7).sum() > 0


def test_bbox_canvas_equals_full_3x_canvas():
    W, H = 64, 48
    K = intrinsics(80.0, 80.0, 31.5, 23.5)
    rng = np.random.default_rng(0)
    for c in ([-30.0, 0, 100], [0, 25, 90], [0, 0, 60], [200, 0, 100]):
        v, f = _sphere(15.0, c, 3)
        canvas, pad = amodal_canvas(K, W, H, v, f)
        Kl = K.copy()
        Kl[0, 2] += W
        Kl[1, 2] += H
        full = rasterize(Kl, 3 * W, 3 * H, [(v, f)])[0] > 0
        visib = gti.crop_to_image(full, (W, H), (H, W)) & (rng.random((H, W)) > 0.3)
        depth = np.full((H, W), 500.0)
        assert gti.calc_gt_info(canvas, pad, visib, depth) == gti.calc_gt_info(full, (W, H), visib, depth)
        np.testing.assert_array_equal(gti.image_silhouette(canvas, pad, visib), gti.crop_to_image(full, (W, H), (H, W)))
