"""The peel's shader branches (issue 31) change cost, not camera-ray shading.

Oracle: the same tree without the branches' effect. A calyx cap wide enough to cover the whole upper
hemisphere is one tree (the calyx is exactly 0 below the equator), so the default cap must render the same
bytes; with no light bounces every fruit hit is a camera ray, so the camera-ray-only detail must render the
same bytes as full detail everywhere. With bounces the indirect light differs, by noise-level amounts only;
so does the gland normal in closed form against Cycles' Bump node (a second seed is the yardstick).
"""

import numpy as np
import pytest

from conftest import REPO

pytestmark = pytest.mark.render


def _render(bounces: int, cap_margin_m=None, camera_only=True, seed=3, gland="analytic", samples=4):
    pytest.importorskip("bpy")
    from hwangmod.core.geometry import intrinsics, look_at
    from hwangmod.render import peel
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.assets import load_assets

    saved = peel.CAP_MARGIN_M, peel.DETAIL_FOR_CAMERA_RAYS_ONLY, peel.GLAND_NORMAL
    peel.CAP_MARGIN_M = saved[0] if cap_margin_m is None else cap_margin_m
    peel.DETAIL_FOR_CAMERA_RAYS_ONLY, peel.GLAND_NORMAL = camera_only, gland
    try:
        assets = load_assets(REPO / "meshes" / "models", REPO / "meshes" / "occluders", [1, 2])
        cfg = {"width": 96, "height": 96, "samples": samples, "adaptive_threshold": 0.0, "denoiser": "none",
               "light_bounces": bounces, "threads": 1, "filter_width": 0.01, "depth_scale": 0.1}
        R, t = look_at(np.array([60.0, -120.0, 260.0]), [0, 0, 0])  # from above: the calyx faces the camera
        app = {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.4, "bump": 0.2, "ripeness": 0.8,
               "peel_seed": 7.0, "gland_mm": 1.0, "blemish": 0.3, "wind_scar": 0.5, "sooty_mould": 0.0,
               "calyx_mm": 5.0}
        fruits = [{"obj_id": 1, "model": "", "R": np.eye(3), "t": np.zeros(3), "appearance": app},
                  {"obj_id": 2, "model": "", "R": np.eye(3), "t": np.array([75.0, 0.0, 0.0]), "appearance": app}]
        spec = {"image": {"width": 96, "height": 96, "K": intrinsics(150.0, 150.0, 47.5, 47.5)}, "fruits": fruits,
                "occluders": [], "background": {"kind": "sky"}, "views": [{"R_w2c": R, "t_w2c": t, "cycles_seed": seed}],
                "lights": {"sun": {"elevation_deg": 50.0, "azimuth_deg": 30.0, "strength": 3.0, "temperature_k": 5500,
                                   "color": [1, 1, 1]}, "sky_strength": 0.6, "points": []}}
        ren = BlenderRenderer(cfg)
        ren.build(spec, assets)
        return ren.render_view(spec["views"][0])
    finally:
        peel.CAP_MARGIN_M, peel.DETAIL_FOR_CAMERA_RAYS_ONLY, peel.GLAND_NORMAL = saved


def test_calyx_cap_renders_the_bytes_of_one_tree():
    wide = _render(2, cap_margin_m=1.0, camera_only=False)
    cap = _render(2, camera_only=False)
    fruit = (wide["index"] >= 1) & (wide["index"] <= 2)
    assert fruit.sum() > 1500  # both fruit in view
    assert np.array_equal(cap["index"], wide["index"])
    assert np.array_equal(cap["rgb"], wide["rgb"])


def test_camera_ray_detail_leaves_camera_rays_alone():
    full = _render(0, camera_only=False)
    branch = _render(0, camera_only=True)
    assert np.array_equal(branch["rgb"], full["rgb"]) and np.array_equal(branch["depth_mm"], full["depth_mm"])
    # with bounces, only the indirect light off the fruit (no bump there) changes: far below the sample noise
    full2, branch2 = _render(2, camera_only=False), _render(2, camera_only=True)
    other_seed = _render(2, camera_only=False, seed=4)
    fruit = (full2["index"] >= 1) & (full2["index"] <= 2)
    change = np.abs(branch2["rgb"].astype(int) - full2["rgb"].astype(int))[fruit].mean()
    noise = np.abs(other_seed["rgb"].astype(int) - full2["rgb"].astype(int))[fruit].mean()
    assert change < 0.25 * noise, (change, noise)


def test_closed_form_gland_normal_looks_like_the_bump_node():
    """The gland relief's normal from the voronoi gradient in closed form against Cycles' Bump node of the
    same height: the images differ by less than two renders with different seeds do."""
    bump = _render(0, gland="bump", samples=16)
    closed = _render(0, gland="analytic", samples=16)
    other_seed = _render(0, gland="bump", samples=16, seed=4)
    fruit = (bump["index"] >= 1) & (bump["index"] <= 2)
    assert np.array_equal(closed["index"], bump["index"])
    change = np.abs(closed["rgb"].astype(int) - bump["rgb"].astype(int))[fruit].mean()
    noise = np.abs(other_seed["rgb"].astype(int) - bump["rgb"].astype(int))[fruit].mean()
    assert 0 < change < noise, (change, noise)
