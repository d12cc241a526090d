"""The foliage dome's baked cell pattern (issue 31): the same voronoi, looked up instead of evaluated.

Oracles: a brute-force nearest feature point over a 5x5x5 cell neighbourhood (the bake searches 3x3x3), and
Cycles itself: a camera at the dome centre sees, in each pixel, the palette colour of the voronoi distance in
that pixel's ray direction (numpy, from the camera model), the bake's equirectangular mapping included; a
wrong mapping (the image upside down) is far off.
"""

import numpy as np
import pytest

from hwangmod.render import materials


def test_voronoi_f1_is_the_nearest_feature_point():
    x = np.random.default_rng(0).uniform(-20, 20, (400, 3))
    cell = np.floor(x).astype(np.int64)
    offs = np.array(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij")).reshape(3, -1).T
    c = cell[:, None, :] + offs[None]
    pts = c + np.stack([materials._hash01(c, k) for k in range(3)], -1)
    brute = np.sqrt(((pts - x[:, None, :]) ** 2).sum(-1)).min(1)
    assert np.allclose(materials.voronoi_f1(x), brute, atol=1e-5)  # float32, as Cycles
    # one uniform point per unit cell: the nearest lies within sqrt(3) and is ~0.55 away on average
    assert 0.45 < brute.mean() < 0.65 and brute.max() < np.sqrt(3)


def _srgb(lin):
    lin = np.clip(lin, 0, 1)
    return np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055) * 255


@pytest.mark.render
def test_baked_dome_renders_the_voronoi_of_each_pixel_ray():
    pytest.importorskip("bpy")
    from conftest import REPO
    from hwangmod.core.geometry import intrinsics, look_at
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.assets import load_assets

    W, H, scale = 96, 72, 9.0
    K = intrinsics(60.0, 60.0, 47.5, 35.5)
    centre = np.array([0.0, 0.0, 0.0])
    R, t = look_at(centre, [1000.0, 300.0, 250.0])
    bg = {"kind": "foliage", "centre": centre, "radius_mm": 1200.0, "color_a": np.array([0.2, 0.9, 0.4]),
          "color_b": np.array([0.8, 0.1, 0.6]), "noise_scale": scale, "image": ""}
    app = {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.4, "bump": 0.2, "ripeness": 0.8}
    spec = {"image": {"width": W, "height": H, "K": K}, "background": bg,
            "fruits": [{"obj_id": 1, "model": "", "R": np.eye(3), "t": R.T @ np.array([0, 0, -300.0]), "appearance": app}],
            "occluders": [], "views": [{"R_w2c": R, "t_w2c": t, "cycles_seed": 1}],
            "lights": {"sun": {"elevation_deg": 50.0, "azimuth_deg": 30.0, "strength": 3.0, "temperature_k": 5500,
                               "color": [1, 1, 1]}, "sky_strength": 0.6, "points": []}}
    cfg = {"width": W, "height": H, "samples": 1, "adaptive_threshold": 0.0, "denoiser": "none", "light_bounces": 0,
           "threads": 1, "filter_width": 0.01, "depth_scale": 0.1}
    ren = BlenderRenderer(cfg)
    ren.build(spec, load_assets(REPO / "meshes" / "models", REPO / "meshes" / "occluders", [1]))
    rgb = ren.render_view(spec["views"][0])["rgb"].astype(float)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = (R.T @ (np.linalg.inv(K) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))).T  # world = dome frame
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    a, b = materials.BACKGROUND_PALETTES["foliage"]
    ca = np.clip(np.asarray(a) * (0.6 + 0.8 * bg["color_a"]), 0, 1)
    cb = np.clip(np.asarray(b) * (0.6 + 0.8 * bg["color_b"]), 0, 1)

    def expected(dirs):
        f = np.clip(materials.voronoi_f1((0.5 + 0.5 * dirs) * scale), 0, 1)[:, None]
        return _srgb(ca + f * (cb - ca)).reshape(H, W, 3)

    err = np.abs(rgb - expected(d))
    flipped = np.abs(rgb - expected(d * [1, 1, -1]))
    assert np.median(err) <= 1.0 and err.mean() < 1.5, (np.median(err), err.mean())
    assert flipped.mean() > 5 * err.mean() + 3
