"""Outdoor light (issue 14): solar position, sky models and their weights, defaults leaving scenes unchanged,
HDRI maps (resolve, corrupt files), and tiny Cycles renders for exposure, sun/sky agreement, sunlit side and
the HDRI's light direction."""

import hashlib
import json

import numpy as np
import pytest
import trimesh

from conftest import REPO, needs_bpy, write_job
from hwangmod.cli import main
from hwangmod.core.errors import FormatError, SpecError
from hwangmod.core.geometry import intrinsics, look_at
from hwangmod.farm.job import load_job
from hwangmod.scene import lights as L
from hwangmod.scene.assets import load_assets
from hwangmod.scene.draws import stream_rng
from hwangmod.scene.presets import load_preset
from hwangmod.scene.sampler import sample_scene
from hwangmod.scene.spec import spec_to_plain

CYCLES_MARKS = (needs_bpy, pytest.mark.render, pytest.mark.slow)


def cycles(test):
    for mark in CYCLES_MARKS:
        test = mark(test)
    return test


def _cooper_declination(doy):
    """An independent declination (Cooper 1969), degrees."""
    return 23.45 * np.sin(np.radians(360.0 / 365.0 * (284 + doy)))


# ---------------------------------------------------------------- solar position
@pytest.mark.parametrize("lat", [20.0, 30.0, 40.0, -33.0])
def test_equinox_noon_elevation_is_90_minus_latitude(lat):
    el, az = L.solar_position(12.0, 80, lat)  # 21 March: declination ~0
    assert el == pytest.approx(90.0 - abs(lat), abs=0.6)
    assert az == pytest.approx(180.0 if lat > 0 else 0.0, abs=1e-6) or az == pytest.approx(360.0, abs=1e-6)


@pytest.mark.parametrize("doy,lat", [(172, 30.0), (172, 20.0), (355, 35.0), (50, 25.0), (250, 38.0)])
def test_noon_elevation_against_cooper_declination(doy, lat):
    el, az = L.solar_position(12.0, doy, lat)
    d = _cooper_declination(doy)
    assert el == pytest.approx(90.0 - abs(lat - d), abs=1.2)  # Cooper is within ~1 deg of the almanac
    assert (az % 360) == pytest.approx(180.0 if lat > d else 0.0, abs=1e-6) or az == pytest.approx(360.0, abs=1e-6)


def test_equinox_sunrise_east_sunset_west_and_symmetry():
    el, az = L.solar_position(6.0, 80, 30.0)
    assert abs(el) < 0.8 and az == pytest.approx(90.0, abs=1.0)
    el, az = L.solar_position(18.0, 80, 30.0)
    assert abs(el) < 0.8 and az == pytest.approx(270.0, abs=1.0)
    e1, a1 = L.solar_position(9.0, 172, 30.0)
    e2, a2 = L.solar_position(15.0, 172, 30.0)
    assert e1 == pytest.approx(e2, abs=0.2) and a1 == pytest.approx(360.0 - a2, abs=0.3)


def test_solar_position_against_noaa_trig_formula():
    """The textbook zenith / azimuth formulas (arccos form, as in NOAA's solar calculator notes) with the same
    declination series, on random inputs: checks the hour angle and the vector form used by solar_position."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        t, doy, lat = rng.uniform(6, 18), rng.integers(1, 366), rng.uniform(-45, 45)
        g = 2 * np.pi / 365 * (doy - 1 + (t - 12) / 24)
        decl = (0.006918 - 0.399912 * np.cos(g) + 0.070257 * np.sin(g) - 0.006758 * np.cos(2 * g)
                + 0.000907 * np.sin(2 * g) - 0.002697 * np.cos(3 * g) + 0.00148 * np.sin(3 * g))
        ha, phi = np.radians(15 * (t - 12)), np.radians(lat)
        cz = np.sin(phi) * np.sin(decl) + np.cos(phi) * np.cos(decl) * np.cos(ha)
        zen = np.arccos(cz)
        c = (np.sin(decl) - np.sin(phi) * cz) / (np.cos(phi) * np.sin(zen))
        az = np.degrees(np.arccos(np.clip(c, -1, 1)))  # morning; the afternoon mirrors it
        az = az if ha < 0 else 360 - az
        el, a = L.solar_position(t, doy, lat)
        assert el == pytest.approx(90 - np.degrees(zen), abs=1e-6)
        assert min(abs(a - az), 360 - abs(a - az)) < 1e-4


def test_relative_sun_irradiance():
    assert L.relative_sun_irradiance(90.0) == pytest.approx(1.0, abs=1e-3)
    vals = [L.relative_sun_irradiance(e) for e in (2, 5, 10, 20, 45, 90)]
    assert all(a < b for a, b in zip(vals, vals[1:])) and 0.1 < vals[1] < 0.4


# ---------------------------------------------------------------- sampling
# sha256 of the sorted JSON of sample_scene(...) (write_job's job, seed 7), fruit appearance left out (the
# fruit-variety work changed the peel draws on purpose): the sky defaults keep the rest. Pinned before issue
# 14, re-pinned once in issue 25 when the sampler moved to hwangmod.core.exact's machine-independent arithmetic
# (every scene kept its structure and draws; values moved by <= 2e-13 relative). test_determinism.py holds
# these bytes equal across BLAS kernels and CPU feature sets.
BEFORE = {("canopy", 0): "aa43f8e14056b3c7b5490906c7120c4613e86655607e7b2bdc3cdc031b5ca288",
          ("canopy", 1): "96ef26449d4e79566fd99a7712996d00bbc6828015142a1faf25cec051c0e804",
          ("volume", 0): "a903d49add105d2e04a5664591feb6133e65e7ccd03c699383b0c02730e7d205"}


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sky")
    out = {}
    for preset in ("canopy", "volume"):
        job = load_job(write_job(d, name=preset, scene=preset))
        out[preset] = (job, load_assets(job.job["models"], job.job["occluders"], [1, 2]))
    return out


def test_defaults_leave_the_scenes_unchanged(jobs, tmp_path):
    for (preset, k), digest in BEFORE.items():
        job, assets = jobs[preset]
        s = sample_scene(job.preset, job.sampling(), assets, k)
        assert "sky" not in s["lights"] and set(s["lights"]) == {"sun", "sky_strength", "points"}
        plain = spec_to_plain(s)
        for f in plain["fruits"]:
            f.pop("appearance")
        assert hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest() == digest, (preset, k)


def _with(job, **keys):
    p = {s: dict(v) for s, v in job.preset.items()}
    p["lights"].update(keys)
    return p


def test_a_new_sky_changes_only_the_lights(jobs):
    """The sky draws come from the scene's sky stream: fruit, occluders and views stay as they were."""
    job, assets = jobs["volume"]
    a = sample_scene(job.preset, job.sampling(), assets, 0)
    b = sample_scene(_with(job, sky=["physical"], exposure_ev=[-1.0, 1.0]), job.sampling(), assets, 0)
    for key in ("fruits", "occluders", "views", "background"):
        assert repr(a[key]) == repr(b[key]), key
    assert repr(a["lights"]["points"]) == repr(b["lights"]["points"]) and b["lights"]["sky"]["model"] == "physical"


def test_sky_models_chosen_with_the_weights():
    Lp = {k: f.default for k, f in L.SCHEMA.items()}
    Lp.update(sky=["uniform", "physical", "overcast"], sky_weights=[1.0, 2.0, 1.0])
    n = 3000
    models = [L.sample_lights(np.random.default_rng(k), Lp, np.zeros(3), stream_rng(5, k, "sky"))["sky"]["model"]
              for k in range(n)]
    for m, p in (("uniform", 0.25), ("physical", 0.5), ("overcast", 0.25)):
        sd = np.sqrt(n * p * (1 - p))
        assert abs(models.count(m) - n * p) < 4 * sd, (m, models.count(m))
    Lp["sky_weights"] = [0.0]  # resized to every model: zero weights fall back to uniform choice
    assert len({L.sample_lights(np.random.default_rng(0), Lp, np.zeros(3), stream_rng(5, k, "sky"))["sky"]["model"]
                for k in range(60)}) == 3


def test_physical_sun_follows_the_time_of_day():
    Lp = {k: f.default for k, f in L.SCHEMA.items()}
    Lp.update(sky=["physical"], time_of_day_h=[7.0, 18.0], latitude_deg=[20.0, 40.0], exposure_ev=[-1.0, 2.0])
    again = None
    for k in range(200):
        out = L.sample_lights(np.random.default_rng(k), Lp, np.zeros(3), stream_rng(9, k, "sky"))
        sky, sun = out["sky"], out["sun"]
        assert 7.0 <= sky["time_of_day_h"] <= 18.0 and 20.0 <= sky["latitude_deg"] <= 40.0
        assert 1 <= sky["day_of_year"] <= 365 and -1.0 <= sky["exposure_ev"] <= 2.0
        el, compass = L.solar_position(sky["time_of_day_h"], sky["day_of_year"], sky["latitude_deg"])
        assert sun["elevation_deg"] == pytest.approx(el) and el >= Lp["min_sun_elevation_deg"]
        assert sun["azimuth_deg"] == pytest.approx((sky["north_azimuth_deg"] - compass) % 360)
        if k == 3:
            again = out
    assert L.sample_lights(np.random.default_rng(3), Lp, np.zeros(3), stream_rng(9, 3, "sky")) == again


def test_overcast_has_a_weak_wide_sun():
    Lp = {k: f.default for k, f in L.SCHEMA.items()}
    Lp.update(sky=["overcast"])
    for k in range(50):
        out = L.sample_lights(np.random.default_rng(k), Lp, np.zeros(3), stream_rng(2, k, "sky"))
        assert 0.2 <= out["sun"]["strength"] <= 0.8 and 30.0 <= out["sky"]["sun_angle_deg"] <= 60.0
        assert 1.2 <= out["sky_strength"] <= 2.4


# ---------------------------------------------------------------- HDRI maps
def _exr(path, rgb, zip_=True):
    import OpenEXR

    hdr = {"compression": OpenEXR.ZIP_COMPRESSION if zip_ else OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(hdr, {"RGB": np.ascontiguousarray(rgb, np.float32)}).write(str(path))


def _preset(tmp_path, lights_toml):
    p = tmp_path / "preset.toml"
    p.write_text(f'[scene]\nlayout = "single"\n[lights]\n{lights_toml}\n[background]\nkinds = ["sky"]\n')
    return p


def test_hdri_dir_relative_to_the_preset_and_picked_per_scene(tmp_path):
    (tmp_path / "maps").mkdir()
    for name in ("a.exr", "b.exr"):
        _exr(tmp_path / "maps" / name, np.ones((8, 16, 3)))
    (tmp_path / "maps" / "notes.txt").write_text("ignored")
    p = load_preset(_preset(tmp_path, 'sky = ["hdri"]\nhdri_dir = "maps"'))
    assert p["lights"]["hdri_dir"] == str((tmp_path / "maps").resolve())
    picks = {L.sample_lights(np.random.default_rng(0), p["lights"], np.zeros(3), stream_rng(1, k, "sky"))["sky"]["hdri"]
             for k in range(40)}
    assert picks == {str((tmp_path / "maps" / n).resolve()) for n in ("a.exr", "b.exr")}


@pytest.mark.parametrize("name,data", [("bad.exr", b"not an exr" * 20), ("bad.hdr", b"P6 1 1 255\n\x00\x00\x00"),
                                       ("short.hdr", b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n")])
def test_corrupt_hdri_is_one_line_naming_the_file(tmp_path, name, data, capsys):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / name).write_bytes(data)
    pre = _preset(tmp_path, 'sky = ["uniform", "hdri"]\nhdri_dir = "maps"')
    with pytest.raises(FormatError, match=name):
        load_preset(pre)
    job = tmp_path / "job.toml"
    job.write_text(write_job(tmp_path).read_text().replace(str(REPO / "scenes" / "volume.toml"), str(pre)))
    rc = main(["render", str(job)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and name in err[0], err


def test_hdri_errors_in_the_preset(tmp_path):
    with pytest.raises(SpecError, match="needs hdri_dir"):
        load_preset(_preset(tmp_path, 'sky = ["hdri"]'))
    with pytest.raises(SpecError, match="does not exist"):
        load_preset(_preset(tmp_path, 'sky = ["hdri"]\nhdri_dir = "nowhere"'))
    with pytest.raises(SpecError, match="unknown sky model"):
        load_preset(_preset(tmp_path, 'sky = ["cloudy"]'))
    with pytest.raises(SpecError, match="0..24"):
        load_preset(_preset(tmp_path, 'time_of_day_h = [5.0, 25.0]'))


# ---------------------------------------------------------------- Cycles
CFG = {"width": 96, "height": 96, "samples": 8, "adaptive_threshold": 0.0, "denoiser": "none", "light_bounces": 2,
       "threads": 1, "filter_width": 0.01, "depth_scale": 0.1}
R_MM = 25.0


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    from hwangmod.bop.ply import MeshData, write_bop_ply
    from hwangmod.scene.assets import SceneAssets, Shape

    d = tmp_path_factory.mktemp("sphere")
    ico = trimesh.creation.icosphere(subdivisions=5, radius=R_MM)
    write_bop_ply(d / "s.ply", MeshData(np.asarray(ico.vertices), np.asarray(ico.faces), None))
    return SceneAssets({1: Shape.load(d / "s.ply")}, {})


def _spec(sky=None, sun_el=40.0, sun_az=30.0, sun_strength=3.0, sky_strength=0.3, cam=(0.0, 0.0, 200.0)):
    W = H = CFG["width"]
    K = intrinsics(200.0, 200.0, (W - 1) / 2, (H - 1) / 2)
    R, t = look_at(np.asarray(cam, float), [0.0, 0.0, 0.0])
    lights = {"sun": {"elevation_deg": sun_el, "azimuth_deg": sun_az, "strength": sun_strength, "temperature_k": 5500,
                      "color": [1, 1, 1]}, "sky_strength": sky_strength, "points": []}
    if sky is not None:
        lights["sky"] = sky
    return {"image": {"width": W, "height": H, "K": K},
            "fruits": [{"obj_id": 1, "R": np.eye(3), "t": np.zeros(3),
                        "appearance": {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.9, "bump": 0.0}}],
            "occluders": [], "lights": lights, "background": {"kind": "sky"},
            "views": [{"R_w2c": R, "t_w2c": t, "cycles_seed": 3}]}


def _render(renderer, spec, assets, combined=False):
    renderer.build(spec, assets)
    passes = renderer.render_view(spec["views"][0])
    if combined:  # the float Combined pass of the RGB render, as the EXR holds it
        passes["combined"] = passes["rgb_linear"].astype(float)
    return passes


def _normals(spec):
    """Analytic ray-sphere hits through every pixel centre -> (mask, world normals)."""
    v = spec["views"][0]
    K, R, t = spec["image"]["K"], np.asarray(v["R_w2c"]), np.asarray(v["t_w2c"])
    W = H = CFG["width"]
    u, w = np.meshgrid(np.arange(W), np.arange(H))
    d = (np.linalg.inv(K) @ np.stack([u.ravel(), w.ravel(), np.ones(W * H)])).T @ R  # world ray directions
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = -R.T @ t
    b = d @ c
    disc = b ** 2 - (c @ c - R_MM ** 2)
    hit = disc > 0
    s = -b - np.sqrt(np.where(hit, disc, 0))
    n = (c + s[:, None] * d) / R_MM
    return hit.reshape(H, W), n.reshape(H, W, 3)


def _lit_direction(passes, spec):
    """Brightness-weighted mean normal of the visible sphere (unit), and bright-half / dark-half means
    about a given direction (returned as a function)."""
    hit, n = _normals(spec)
    hit &= passes["index"] > 0
    lum = passes["rgb"].astype(float).mean(-1)
    m = (n[hit] * lum[hit, None]).sum(0)

    def halves(s):
        f = n[hit] @ s
        return lum[hit][f > 0.2].mean(), lum[hit][f < -0.2].mean()
    return m / np.linalg.norm(m), halves


@pytest.fixture(scope="module")
def renderer():
    pytest.importorskip("bpy")
    from hwangmod.render.blender import BlenderRenderer

    return BlenderRenderer(CFG)


def _angle(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


@cycles
def test_exposure_scales_the_combined_pass(renderer, sphere):
    base = _render(renderer, _spec(), sphere, combined=True)["combined"]
    same = _render(renderer, _spec({"model": "uniform", "exposure_ev": 0.0}), sphere, combined=True)["combined"]
    np.testing.assert_array_equal(base, same)  # uniform sky at 0 EV renders exactly today's image
    for ev in (1.0, -1.5):
        img = _render(renderer, _spec({"model": "uniform", "exposure_ev": ev}), sphere, combined=True)["combined"]
        ratio = img[base > 1e-3] / base[base > 1e-3]
        assert np.median(ratio) == pytest.approx(2.0 ** ev, rel=0.01) and np.percentile(abs(ratio / 2 ** ev - 1), 95) < 0.05


@cycles
def test_sun_lamp_and_sky_sun_agree(renderer, sphere):
    """The lamp points where the sky texture's sun is: lamp matrix vs node angles, and a render lit by the
    sky's own sun disc (lamp off) brightest on the lamp's side."""
    import bpy

    from hwangmod.render.world import sky_sun_direction, sun_direction

    for el, az in ((35.0, 30.0), (15.0, 200.0), (60.0, 290.0)):
        spec = _spec({"model": "physical", "exposure_ev": 0.0, "aerosol_density": 1.0}, sun_el=el, sun_az=az)
        renderer.build(spec, sphere)
        lamp = np.array(bpy.data.objects["sun"].matrix_world)[:3, 2]
        tex = next(n for n in bpy.context.scene.world.node_tree.nodes if n.bl_idname == "ShaderNodeTexSky")
        assert not tex.sun_disc
        np.testing.assert_allclose(lamp, sun_direction(el, az), atol=1e-5)
        np.testing.assert_allclose(sky_sun_direction(tex), lamp, atol=1e-5)
        # independent: Cycles' own sun disc (big, bright) lights the sphere, the lamp is off
        tex.sun_disc, tex.sun_size, tex.sun_intensity = True, np.radians(15.0), 1.0
        bpy.data.objects["sun"].data.energy = 0.0
        passes = renderer.render_view(spec["views"][0])
        lit, _ = _lit_direction(passes, spec)
        s = sun_direction(el, az)
        assert _angle(lit[:2], s[:2]) < 25.0, (el, az, lit, s)


@cycles
@pytest.mark.parametrize("model", ["physical", "overcast"])
def test_sunlit_side_faces_the_sampled_sun(renderer, sphere, model):
    Lp = {k: f.default for k, f in L.SCHEMA.items()}
    Lp.update(sky=[model], time_of_day_h=[7.0, 9.0], overcast_sun_strength=[3.0, 3.0], overcast_sun_angle_deg=[30.0, 30.0],
              overcast_sky_strength=[0.2, 0.2])
    out = L.sample_lights(np.random.default_rng(0), Lp, np.zeros(3), stream_rng(4, 0, "sky"))
    from hwangmod.render.world import sun_direction

    s = sun_direction(out["sun"]["elevation_deg"], out["sun"]["azimuth_deg"])
    spec = _spec(out["sky"], cam=(0.0, 0.0, 200.0))
    spec["lights"] = out
    bright, dark = _lit_direction(_render(renderer, spec, sphere), spec)[1](s)
    assert bright > dark + 20, (bright, dark)


@cycles
def test_hdri_patch_lights_the_sphere_from_the_rotated_direction(renderer, sphere, tmp_path):
    W, H = 64, 32
    img = np.full((H, W, 3), 0.02)
    u0, v0 = 0.3, 0.75  # a bright patch: azimuth 36 deg, elevation 45 deg in map coordinates
    c, r = int(u0 * W), int((1 - v0) * H)  # EXR row 0 is the top (v = 1)
    img[r - 2:r + 2, c - 2:c + 2] = 400.0
    (tmp_path / "maps").mkdir()
    _exr(tmp_path / "maps" / "patch.exr", img)
    p = load_preset(_preset(tmp_path, 'sky = ["hdri"]\nhdri_dir = "maps"\nhdri_strength = [1.0, 1.0]'))
    out = L.sample_lights(np.random.default_rng(0), p["lights"], np.zeros(3), stream_rng(8, 1, "sky"))
    rot = out["sky"]["rotation_deg"]
    d = L.hdri_direction((c + 0.5) / W, 1 - (r + 0.5) / H)
    a = np.radians(-rot)  # the mapping node rotates lookups by +rot: the world sees the map turned by -rot
    expect = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ d
    spec = _spec(out["sky"])
    spec["lights"] = out
    lit, halves = _lit_direction(_render(renderer, spec, sphere), spec)
    bright, dark = halves(expect)
    assert bright > dark + 20 and _angle(lit[:2], expect[:2]) < 25.0, (rot, lit, expect, bright, dark)


@needs_bpy
def test_truncated_exr_is_a_format_error_not_a_crash(tmp_path):
    import bpy

    from hwangmod.render.world import load_hdri

    _exr(tmp_path / "ok.exr", np.ones((32, 64, 3)), zip_=False)
    data = (tmp_path / "ok.exr").read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 3])
    assert L.check_hdri(tmp_path / "cut.exr") == (64, 32)  # the header alone reads
    with pytest.raises(FormatError, match="cut.exr"):
        load_hdri(bpy, tmp_path / "cut.exr")  # Blender 5.0.1 itself would crash (SIGSEGV) on it
    assert tuple(load_hdri(bpy, tmp_path / "ok.exr").size) == (64, 32)


@needs_bpy
@pytest.mark.render
def test_truncated_exr_at_render_time_is_one_line_exit_2(tmp_path, capsys):
    """The header reads, so the preset loads; the renderer's full decode stops it before Blender would crash."""
    (tmp_path / "maps").mkdir()
    _exr(tmp_path / "maps" / "cut.exr", np.ones((32, 64, 3)), zip_=False)
    data = (tmp_path / "maps" / "cut.exr").read_bytes()
    (tmp_path / "maps" / "cut.exr").write_bytes(data[: len(data) // 3])
    pre = _preset(tmp_path, 'sky = ["hdri"]\nhdri_dir = "maps"')
    load_preset(pre)
    job = tmp_path / "job.toml"
    job.write_text(write_job(tmp_path, scenes=1, views=1, width=64, height=48, samples=1).read_text()
                   .replace(str(REPO / "scenes" / "volume.toml"), str(pre)))
    rc = main(["render", str(job)])
    out = capsys.readouterr()
    lines = [ln for ln in out.err.replace("\r", "\n").splitlines() if "error" in ln.lower()]
    assert rc == 2 and len(lines) == 1 and "cut.exr" in lines[0] and "decoded" in lines[0], out.err
    assert "EXR_ERR" not in out.err + out.out
