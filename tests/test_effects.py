"""Camera effects (hwangmod/sensor/effects.py): each effect against an independent expectation, labels unchanged,
per-image JPEG quality, determinism and bad input."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_render import cycles

from conftest import write_job
from hwangmod.cli import main
from hwangmod.core.geometry import intrinsics
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job
from hwangmod.scene.spec import load_spec
from hwangmod.sensor import effects as fx

ALL_ON = """[sequence]
enabled = true
start_mm = 600.0
end_mm = 300.0
[effects]
noise = true
exposure = true
white_balance = true
vignetting = true
depth_of_field = true
focal_length_mm = 6.0
motion_blur = true
shutter = [0.2, 0.5]
jpeg = true
jpeg_quality = [60, 70]
"""


# --- single effects ----------------------------------------------------------------------------------------

def test_noise_variance_follows_the_poisson_gaussian_line():
    """Flat grey images at several levels: the fitted variance-mean line has slope 1/full_well and
    intercept (read/full_well)^2."""
    fw, read = 2000.0, 20.0
    a, b = 1 / fw, (read / fw) ** 2
    levels = np.array([0.0, 0.05, 0.2, 0.4, 0.6, 0.8])
    means, varis = [], []
    for j, lv in enumerate(levels):
        img = np.full((200, 200, 3), lv, np.float32)
        out = fx.apply_effects(img, np.zeros((200, 200)), {"full_well_e": fw, "read_noise_e": read, "noise_seed": j},
                               intrinsics(100, 100, 99.5, 99.5))
        means.append(out.mean())
        varis.append(out.var())
    slope, icpt = np.polyfit(means, varis, 1)
    assert slope == pytest.approx(a, rel=0.03)
    assert icpt == pytest.approx(b, rel=0.1)
    assert np.allclose(means, levels, atol=1e-3)  # zero-mean noise
    assert varis[0] == pytest.approx(b, rel=0.02)  # the dark frame: read noise only


def test_exposure_and_white_balance_scale_the_linear_image_exactly():
    img = np.random.default_rng(0).random((30, 40, 3), dtype=np.float32)
    p = {"exposure_ev": 0.5, "wb_gains": [0.9, 1.0, 1.1]}
    out = fx.apply_effects(img, np.zeros((30, 40)), p, intrinsics(40, 40, 19.5, 14.5))
    expect = img.astype(np.float64) * np.sqrt(2.0) * np.array([0.9, 1.0, 1.1])
    np.testing.assert_allclose(out, expect, rtol=1e-6)


def test_sampled_parameters_stay_in_their_ranges_and_only_on_effects_draw():
    cfg = {**{k: f.default for k, f in fx.SCHEMA.items()}, "exposure": True, "white_balance": True, "jpeg": True}
    rng = np.random.default_rng(3)
    ps = [fx.sample_effects(cfg, rng) for _ in range(200)]
    assert all(set(p) == {"exposure_ev", "wb_gains", "jpeg_quality"} for p in ps)
    ev = np.array([p["exposure_ev"] for p in ps])
    assert ev.min() >= -0.7 and ev.max() <= 0.7 and ev.std() > 0.2
    assert {p["jpeg_quality"] for p in ps} == set(range(70, 96))  # whole range, both ends included
    assert all(p["wb_gains"][1] == 1.0 and 0.9 <= p["wb_gains"][0] <= 1.1 for p in ps)
    assert fx.sample_effects({k: f.default for k, f in fx.SCHEMA.items()}, rng) == {}


def test_vignetting_is_one_at_the_principal_point_and_cos4_at_the_corners():
    W, H, s = 101, 81, 0.25
    v = fx.vignetting_map(W, H, intrinsics(80, 80, 50, 40), s)
    assert v[40, 50] == 1.0
    for y, x in ((0, 0), (0, W - 1), (H - 1, 0), (H - 1, W - 1)):
        assert v[y, x] == pytest.approx(1 - s, rel=1e-5)
    # cos^4 law in between: the angle at the corner fixes f_v, then cos^4(atan(r / f_v)) anywhere
    f_v = np.hypot(50, 40) / np.tan(np.arccos((1 - s) ** 0.25))
    assert v[40, 0] == pytest.approx(np.cos(np.arctan(50 / f_v)) ** 4, rel=1e-5)
    assert v[40, 0] > v[0, 0] and v[0, 50] > v[0, 0]
    # off-centre principal point: only the farthest corner loses s
    v2 = fx.vignetting_map(W, H, intrinsics(80, 80, 30, 20), s)
    assert v2[H - 1, W - 1] == pytest.approx(1 - s, rel=1e-5) and v2[0, 0] > 1 - s + 0.1


def _disc_edge_fraction(d, R):
    """Fraction of a disc of radius R beyond a line at signed distance d from its centre."""
    d = np.clip(d, -R, R)
    return (R * R * np.arccos(d / R) - d * np.sqrt(R * R - d * d)) / (np.pi * R * R)


def test_dof_plane_at_the_focus_distance_stays_sharp():
    img = np.random.default_rng(1).random((60, 80, 3), dtype=np.float32)
    p = {"dof": {"focal_length_mm": 8.0, "f_number": 1.4, "focus_mm": 300.0}}
    out = fx.apply_effects(img, np.full((60, 80), 300.0), p, intrinsics(600, 600, 39.5, 29.5))
    assert np.array_equal(out, img)


def test_dof_far_plane_edge_spread_matches_the_thin_lens_circle_of_confusion():
    f, N, zf, fxp, z = 8.0, 1.4, 300.0, 600.0, 3000.0
    coc = f * fxp * abs(z - zf) / (N * z * (zf - f))  # thin lens, pixel pitch f / fx: 10.57 px
    W, H = 120, 40
    img = np.zeros((H, W, 3), np.float32)
    img[:, 60:] = 1.0
    out = fx.apply_effects(img, np.full((H, W), z), {"dof": {"focal_length_mm": f, "f_number": N, "focus_mm": zf}},
                           intrinsics(fxp, fxp, 59.5, 19.5))
    row = out[20, :, 0]
    u = np.arange(W)
    expect = _disc_edge_fraction(59.5 - u, coc / 2)
    err = np.abs(row - expect).max()
    assert err < 0.03
    # and the profile tells the right CoC from a 20 % wrong one
    assert err < 0.5 * min(np.abs(row - _disc_edge_fraction(59.5 - u, 0.4 * coc)).max(),
                           np.abs(row - _disc_edge_fraction(59.5 - u, 0.6 * coc)).max())
    w10_90 = np.interp(0.9, row[40:80], u[40:80]) - np.interp(0.1, row[40:80], u[40:80])
    assert 0.5 * coc < w10_90 < coc


def test_dof_sharp_foreground_does_not_bleed_into_the_blurred_background():
    """A red square at the focus distance before a far green-blue textured wall: the wall is blurred, the
    square stays exactly sharp and no red reaches the wall (a plain gather blur would smear it)."""
    rng = np.random.default_rng(2)
    H, W = 80, 80
    img = np.zeros((H, W, 3), np.float32)
    img[..., 1:] = rng.random((H, W, 2), dtype=np.float32)
    depth = np.full((H, W), 4000.0)
    img[25:55, 25:55] = [1.0, 0.0, 0.0]
    depth[25:55, 25:55] = 300.0
    out = fx.apply_effects(img, depth, {"dof": {"focal_length_mm": 8.0, "f_number": 1.4, "focus_mm": 300.0}},
                           intrinsics(600, 600, 39.5, 39.5))
    sq = depth == 300.0
    assert np.array_equal(out[sq], img[sq])
    assert np.abs(out[~sq, 0]).max() < 1e-6
    assert out[~sq, 1].std() < 0.5 * img[~sq, 1].std()  # the wall is blurred


def test_motion_blur_of_a_translating_camera_follows_the_predicted_image_motion():
    """A bright dot on a fronto-parallel plane at 1 m; the camera translates by t per frame interval: the
    dot becomes a segment along (tx, ty) of length shutter * fx * |t| / Z, centred on the dot."""
    W = H = 121
    K = intrinsics(500, 500, 60, 60)
    img = np.zeros((H, W, 3), np.float32)
    img[60, 60] = 1.0
    t, s, Z = np.array([60.0, 30.0, 0.0]), 0.5, 1000.0
    out = fx.apply_effects(img, np.full((H, W), Z), {"shutter": s}, K, motion=(np.eye(3), t))[..., 0]
    L = s * 500 * np.hypot(60, 30) / Z  # 16.8 px
    assert out.sum() == pytest.approx(1.0, rel=0.01)
    yy, xx = np.mgrid[:H, :W]
    w = out / out.sum()
    mx, my = (w * xx).sum(), (w * yy).sum()
    assert abs(mx - 60) < 0.2 and abs(my - 60) < 0.2
    C = np.cov(np.stack([xx.ravel() - mx, yy.ravel() - my]), aweights=w.ravel())
    evals, evecs = np.linalg.eigh(C)
    axis = evecs[:, 1] * np.sign(evecs[0, 1])
    assert np.degrees(np.arccos(abs(axis @ (t[:2] / np.hypot(*t[:2]))))) < 2.0
    assert np.sqrt(12 * evals[1]) == pytest.approx(L, rel=0.06)  # a uniform segment: variance L^2 / 12
    assert evals[0] < 0.5


def test_coc_matches_the_lens_equation():
    """Blur-disc diameter from image distances (1/f = 1/z + 1/v): aperture f/N times |v - v_f| / v, over the
    pixel pitch f/fx; sign: + behind the focus plane, - in front; depth 0 (no surface) is infinity."""
    f, N, zf, fxp = 1.88, 2.0, 500.0, 615.0
    z = np.array([150.0, 300.0, 500.0, 2000.0, 1e7])
    v, vf = f * z / (z - f), f * zf / (zf - f)
    expect = (f / N) * np.abs(v - vf) / v / (f / fxp) * np.sign(z - zf)
    np.testing.assert_allclose(fx.coc_px(z, fxp, f, N, zf), expect, rtol=1e-9, atol=1e-9)
    assert fx.coc_px(np.array([0.0]), fxp, f, N, zf)[0] == pytest.approx(f * fxp / (N * (zf - f)))


def test_motion_of_a_rotating_camera_moves_the_sky_by_fx_tan_angle():
    """A pan about the camera's y axis: a point at infinity on the optical axis moves by fx * tan(angle),
    whatever the translation."""
    K = intrinsics(500, 500, 60, 40)
    ang = np.radians(4.0)
    R = np.array([[np.cos(ang), 0, -np.sin(ang)], [0, 1, 0], [np.sin(ang), 0, np.cos(ang)]])
    depth = np.zeros((81, 121))
    f = fx.image_motion(depth, K, R, np.array([50.0, 0, 0]), 0.5)
    assert f[40, 60, 0] == pytest.approx(-500 * np.tan(ang / 2), rel=1e-4) and abs(f[40, 60, 1]) < 1e-4


def test_frame_motion_of_a_sequence():
    """Camera frames 10 mm apart along world x: motion = (I, -10 mm x) in camera coordinates, the last
    frame continues it."""
    views = [{"R_w2c": np.eye(3), "t_w2c": -np.array([10.0 * i, 0, 0])} for i in range(3)]
    for i in range(3):
        R, t = fx.frame_motion(views, i)
        np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(t, [-10.0, 0, 0], atol=1e-12)
    assert fx.frame_motion(views[:1], 0) is None


# --- jobs ----------------------------------------------------------------------------------------------------

def _job(tmp_path, name, extra="", scenes=2, views=3):
    return write_job(tmp_path, name, scenes=scenes, views=views, width=96, height=72,
                     extra='engine = "raster"\n' + extra)


def _files(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts}


_LIBJPEG_LUMA = np.array([16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69,
                          56, 14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104,
                          113, 92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99])


def jpeg_quality_of(path) -> int:
    """The libjpeg quality whose scaled luminance table equals the file's (Annex K table; order-free)."""
    q = np.sort(np.asarray(Image.open(path).quantization[0]))
    for quality in range(1, 101):
        scale = 5000 / quality if quality < 50 else 200 - 2 * quality
        if np.array_equal(np.sort(np.clip((_LIBJPEG_LUMA * scale + 50) // 100, 1, 255)), q):
            return quality
    raise AssertionError(f"{path}: no libjpeg quality matches")


def test_every_effect_on_changes_rgb_only_and_jpeg_quality_follows_the_range(tmp_path):
    on = render_job(_job(tmp_path, "on", ALL_ON), progress=False)
    off = render_job(_job(tmp_path, "off", ALL_ON.split("[effects]")[0]), progress=False)
    assert on.stages["effects"] > 0 and "effects" not in off.stages
    a, b = _files(Path(on.out)), _files(Path(off.out))
    assert a.keys() == b.keys()
    rgb = [k for k in a if "/rgb/" in k]
    spec = [k for k in a if k.endswith("scene_spec.json")]
    assert len(rgb) == 6 and len(spec) == 2
    for k in a:
        if k not in rgb and k not in spec:
            assert a[k] == b[k], k  # masks, depth and every JSON
    assert all(a[k] != b[k] for k in rgb)
    qs = []
    for sd in sorted(d for d in (Path(on.out) / "train_pbr").iterdir() if d.is_dir()):
        views = load_spec(sd / "scene_spec.json")["views"]
        for im, v in enumerate(views):
            q = jpeg_quality_of(sd / "rgb" / f"{im:06d}.jpg")
            assert q == v["effects"]["jpeg_quality"] and 60 <= q <= 70
            assert {"shutter", "dof", "exposure_ev", "wb_gains", "vignetting_corner", "noise_seed"} <= set(v["effects"])
            qs.append(q)
        assert "effects" not in load_spec(Path(off.out) / "train_pbr" / sd.name / "scene_spec.json")["views"][0]
    assert len(set(qs)) > 1
    assert all(jpeg_quality_of(Path(off.out) / k) == 95 for k in rgb)


def test_effects_are_deterministic(tmp_path):
    a = render_job(_job(tmp_path, "a", ALL_ON, scenes=1), progress=False)
    b = render_job(_job(tmp_path, "b", ALL_ON, scenes=1), progress=False)
    assert _files(Path(a.out)) == _files(Path(b.out))


def test_effects_off_and_no_section_give_the_same_bytes(tmp_path):
    a = render_job(_job(tmp_path, "a", scenes=1), progress=False)
    b = render_job(_job(tmp_path, "b", "[effects]\nnoise = false\njpeg_quality = [50, 60]\n", scenes=1), progress=False)
    assert _files(Path(a.out)) == _files(Path(b.out))


def test_render_jpeg_quality_is_honoured(tmp_path):
    """The job's fixed [render] jpeg_quality (before the effects, the writer always used 95)."""
    s = render_job(_job(tmp_path, "q", "jpeg_quality = 80\n", scenes=1, views=1), progress=False)
    assert jpeg_quality_of(Path(s.out) / "train_pbr" / "000000" / "rgb" / "000000.jpg") == 80


def test_motion_blur_is_off_outside_sequences(tmp_path):
    spec = load_job(_job(tmp_path, "a", "[effects]\nmotion_blur = true\n"))
    assert fx.sample_effects(spec.effects, np.random.default_rng(0), sequence=False) == {}
    assert "shutter" in fx.sample_effects(spec.effects, np.random.default_rng(0), sequence=True)


@pytest.mark.parametrize("extra,text", [
    ("[effects]\njpeg_quality = [50, 120]\n", "effects.jpeg_quality]: must be within 1..100"),
    ("[effects]\nblur = true\n", "effects.blur]: unknown key"),
    ("[effects]\nvignetting_corner = [0.1, 1.0]\n", "effects.vignetting_corner"),
    ("[effects]\nshutter = [0.5, 0.2]\n", "effects.shutter]: min 0.5 is greater than max 0.2"),
    ("[effects]\nfocus_mm = 1.0\n", "effects.focus_mm]: must be greater than focal_length_mm"),
    ("[effects]\njpeg_quality = [70.5, 90]\n", "effects.jpeg_quality]: must be whole numbers"),
    ("jpeg_quality = 101\n", "render.jpeg_quality]: must be within 1..100"),
])
def test_bad_effects_input_is_one_line_and_exit_2(tmp_path, capsys, extra, text):
    rc = main(["render", str(_job(tmp_path, "bad", extra))])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("hwangmod: error: ") and text in lines[0], err


@cycles
def test_cycles_job_with_every_effect_on_keeps_labels(tmp_path):
    extra = "threads = 1\n" + ALL_ON
    on = render_job(write_job(tmp_path, "on", scenes=1, views=2, width=64, height=48, samples=2, extra=extra),
                    progress=False)
    off = render_job(write_job(tmp_path, "off", scenes=1, views=2, width=64, height=48, samples=2,
                               extra=extra.split("[effects]")[0]), progress=False)
    a, b = _files(Path(on.out)), _files(Path(off.out))
    assert a.keys() == b.keys()
    for k in a:
        if "/rgb/" in k:
            assert a[k] != b[k], k
        elif not k.endswith("scene_spec.json"):
            assert a[k] == b[k], k


def test_read_passes_returns_the_linear_combined_pass(tmp_path):
    """A hand-written multilayer EXR: rgb_linear is the Combined pass as stored, rgb stays its sRGB bytes."""
    OpenEXR = pytest.importorskip("OpenEXR")
    from hwangmod.render.exr import linear_to_srgb8, read_passes

    rng = np.random.default_rng(0)
    ch = {f"ViewLayer.Combined.{c}": rng.random((12, 16), dtype=np.float32) * 1.2 for c in "RGBA"}
    ch["ViewLayer.Depth.Z"] = np.full((12, 16), 0.5, np.float32)
    ch["ViewLayer.Object Index.X"] = np.ones((12, 16), np.float32)
    lin = np.stack([ch[f"ViewLayer.Combined.{c}"] for c in "RGB"], -1)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, ch) as f:
        f.write(str(tmp_path / "v.exr"))
    p = read_passes(tmp_path / "v.exr")
    assert p["rgb_linear"].dtype == np.float32 and np.array_equal(p["rgb_linear"], lin)
    assert np.array_equal(p["rgb"], linear_to_srgb8(lin.astype(np.float64)))


def test_raster_engine_linear_rgb_round_trips_to_its_bytes():
    from hwangmod.render.exr import linear_to_srgb8, srgb8_to_linear

    levels = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, -1)
    assert np.array_equal(linear_to_srgb8(srgb8_to_linear(levels)), levels)
