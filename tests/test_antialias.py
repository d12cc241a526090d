"""Anti-aliased RGB with exact labels: the RGB uses a wide pixel filter, labels come from a pixel-centre pass.

Oracles: the analytic sphere and hwangmod's own rasteriser (labels), the sky and peel colours (RGB mixing),
and a second render with another filter (labels unchanged).
"""

import numpy as np
import pytest
from test_render import CFG, _analytic_sphere, _scene_files, _sphere_scene, _sphere_spec, cycles

from conftest import needs_bpy, write_job
from hwangmod.farm.runner import render_job
from hwangmod.render import blender as blender_mod


def test_label_pass_needed_only_for_wide_filters():
    assert blender_mod.needs_label_pass({"filter_width": 1.5})
    assert not blender_mod.needs_label_pass({"filter_width": blender_mod.LABEL_FILTER_WIDTH_PX})
    assert not blender_mod.needs_label_pass({})
    assert blender_mod.needs_label_pass({"filter_width": 0.01, "pixel_filter": "box"})


def _render_sphere(tmp_path, **cfg):
    from hwangmod.render.blender import BlenderRenderer

    r = 25.0
    assets, K, W, H, R, t = _sphere_scene(tmp_path, r)
    eng = BlenderRenderer(dict(CFG, threads=1, **cfg))
    spec = _sphere_spec(K, W, H, R, t)
    spec["lights"]["sky_strength"] = 1.5  # a bright sky behind a dark, matte sphere: far-apart colours
    spec["fruits"][0]["appearance"].update(value_scale=0.0, roughness=1.0)
    eng.build(spec, assets)
    passes = eng.render_view({"R_w2c": R, "t_w2c": t, "cycles_seed": 3})
    return passes, assets, K, W, H, R, t, r


@cycles
def test_wide_filter_keeps_sphere_labels_exact(tmp_path):
    """Blackman-Harris 1.5 px RGB, yet the index pass equals the analytic disc and the rasteriser bit for bit."""
    from hwangmod.core.raster import rasterize

    passes, assets, K, W, H, R, t, r = _render_sphere(tmp_path, filter_width=1.5, samples=8)
    hit, z_true, _ = _analytic_sphere(K, W, H, R, t, r)
    vis = passes["index"] == 1
    assert vis.sum() > 500 and (vis == hit).all()
    m = assets.models[1].mesh
    _, idx = rasterize(K, W, H, [(m.vertices @ R.T + t, m.faces)])
    assert ((idx == 1) == vis).all()
    narrow, *_ = _render_sphere(tmp_path, filter_width=0.01, samples=8)
    assert (narrow["index"] == passes["index"]).all() and (narrow["depth_mm"] == passes["depth_mm"]).all()


def _edge_mixing(rgb, mask, band=3):
    """Fraction of the sky pixels touching the silhouette (outside it, 4-neighbours of a sphere pixel) whose
    luminance is pulled towards the sphere's by more than 2 % of the gap between the two pure colours (the
    medians of pixels at least ``band`` px inside / outside); the sky is a uniform, noise-free emitter, so
    only the pixel filter can mix sphere light into them."""
    import cv2

    lum = rgb.astype(float) @ [0.299, 0.587, 0.114]
    k = np.ones((3, 3), np.uint8)
    m8 = mask.astype(np.uint8)
    ring = cv2.dilate(m8, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))).astype(bool) & ~mask
    inside = cv2.erode(m8, k, iterations=band).astype(bool)
    outside = ~cv2.dilate(m8, k, iterations=band).astype(bool)
    a, b = np.median(lum[inside]), np.median(lum[outside])
    pulled = np.abs(lum[ring] - b) > 0.02 * abs(a - b)
    return float(pulled.mean()), abs(a - b)


@cycles
def test_rgb_mixes_fruit_and_background_along_the_silhouette(tmp_path):
    wide, *_ = _render_sphere(tmp_path, filter_width=1.5, samples=16)
    narrow, *_ = _render_sphere(tmp_path, filter_width=0.01, samples=16)
    mask = narrow["index"] == 1
    mixed_wide, gap = _edge_mixing(wide["rgb"], mask)
    mixed_narrow, _ = _edge_mixing(narrow["rgb"], mask)
    assert gap > 40  # a dark sphere against the sky: the two colours are far apart
    assert mixed_wide > 0.5 and mixed_narrow == 0.0, (mixed_wide, mixed_narrow)


@pytest.mark.slow
@needs_bpy
@pytest.mark.render
def test_labels_do_not_change_with_the_rgb_filter(tmp_path):
    """A canopy job (fruit, leaves, branches) under three RGB filters: masks, depth and every JSON identical."""
    outs = []
    for name, extra in (("narrow", "filter_width = 0.01"), ("bh", "filter_width = 1.5"),
                        ("gauss", 'filter_width = 2.0\npixel_filter = "gaussian"')):
        job = write_job(tmp_path, name=name, scenes=1, views=2, width=96, height=72, samples=2, scene="canopy",
                        extra=extra + "\nthreads = 1")
        render_job(job, progress=False)
        outs.append(tmp_path / f"out-{name}")
    files = [_scene_files(o) for o in outs]
    assert files[0].keys() == files[1].keys() == files[2].keys() and len(files[0]) > 10
    for f in files[1:]:
        assert [k for k in files[0] if files[0][k] != f[k]] == []
    rgb = [sorted((o / "train_pbr" / "000000" / "rgb").iterdir()) for o in outs]
    assert rgb[0][0].read_bytes() != rgb[1][0].read_bytes() != rgb[2][0].read_bytes()
