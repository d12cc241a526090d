"""Render quality: the PSNR/SSIM of bench/quality.py, each preset's default sample budget, and labels that
never depend on the RGB settings (samples, adaptive sampling, denoiser, bounces)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import REPO, label_bytes, needs_bpy, write_job
from hwangmod.bop import layout
from hwangmod.cli import main
from hwangmod.farm.job import QUALITY_DEFAULTS, load_job
from hwangmod.farm.runner import render_job
from hwangmod.render.quality import cheapest, fruit_mask, psnr, ssim
from hwangmod.scene.index_pass import DOME_ID, OCCLUDER_ID0, fruit_index
from hwangmod.scene.presets import load_preset

skimage_metrics = pytest.importorskip("skimage.metrics")


def _images(seed=0, shape=(48, 64, 3)):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, shape).astype(np.uint8)
    noisy = np.clip(ref + rng.normal(0, 6, shape), 0, 255).astype(np.uint8)
    return ref, noisy


def test_psnr_equals_scikit_image_and_the_masked_mse():
    ref, noisy = _images()
    assert psnr(noisy, ref) == pytest.approx(skimage_metrics.peak_signal_noise_ratio(ref, noisy, data_range=255), abs=1e-9)
    mask = np.zeros(ref.shape[:2], bool)
    mask[10:20, 5:40] = True
    mse = ((noisy[mask].astype(float) - ref[mask]) ** 2).mean()
    assert psnr(noisy, ref, mask) == pytest.approx(10 * np.log10(255 ** 2 / mse), abs=1e-9)
    assert psnr(ref, ref) == float("inf")


def test_ssim_of_constant_images_is_the_luminance_term():
    """Constant images a and b: zero variances, so SSIM = (2ab + C1) / (a² + b² + C1), C1 = (0.01·255)²."""
    a, b = 100.0, 120.0
    c1 = (0.01 * 255) ** 2
    x = np.full((32, 32, 3), a, np.uint8)
    y = np.full((32, 32, 3), b, np.uint8)
    assert ssim(y, x) == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), rel=1e-9)
    assert ssim(x, x) == pytest.approx(1.0)


def test_masked_ssim_averages_the_map_over_the_mask_only():
    ref, noisy = _images(1)
    img = ref.copy()
    img[:, 32:] = noisy[:, 32:]  # right half noisy, left half exact
    left = np.zeros(ref.shape[:2], bool)
    left[:, :20] = True  # beyond the 11x11 window's reach of the noisy half
    assert ssim(img, ref, left) == pytest.approx(1.0)
    _, full = skimage_metrics.structural_similarity(img, ref, data_range=255, channel_axis=2, gaussian_weights=True,
                                                    sigma=1.5, use_sample_covariance=False, full=True)
    assert ssim(img, ref, ~left) == pytest.approx(full.mean(axis=2)[~left].mean()) and ssim(img, ref, ~left) < 1.0
    assert ssim(img, ref) == pytest.approx(full.mean())


def test_bad_shapes_and_empty_masks_are_refused():
    ref, noisy = _images()
    with pytest.raises(ValueError, match="both be"):
        psnr(noisy[:, :, 0], ref)
    with pytest.raises(ValueError, match="no pixel"):
        psnr(noisy, ref, np.zeros(ref.shape[:2], bool))


def test_fruit_mask_and_the_cheapest_setting():
    index = np.array([[0, fruit_index(0), fruit_index(7), DOME_ID, OCCLUDER_ID0, OCCLUDER_ID0 + 5]])
    assert fruit_mask(index).tolist() == [[False, True, True, False, False, False]]
    rows = [{"samples": 8, "s_per_image": 1.0, "psnr_fruit_min": 30.0},
            {"samples": 64, "s_per_image": 3.0, "psnr_fruit_min": 36.0},
            {"samples": 32, "s_per_image": 2.0, "psnr_fruit_min": 35.0},
            {"samples": 256, "s_per_image": 9.0, "psnr_fruit_min": 40.0}]
    assert cheapest(rows, 35.0)["samples"] == 32
    assert cheapest(rows, 41.0) is None
    rows.append({"samples": 24, "s_per_image": 2.05, "psnr_fruit_min": 37.0})  # as cheap within 5 %, better
    assert cheapest(rows, 35.0)["samples"] == 24
    assert cheapest(rows, 35.0, tolerance=0.0)["samples"] == 32


# ---------------------------------------------------------------- the preset's default quality
def _preset(tmp_path, body):
    text = (REPO / "scenes" / "volume.toml").read_text()
    text = text.split("\n[render]\n")[0] + "\n" + body  # the shipped preset's own [render] replaced
    p = tmp_path / "q.toml"
    p.write_text(text)
    return p


def _job_with(tmp_path, preset, render_lines=""):
    job = write_job(tmp_path, extra=render_lines)
    text = job.read_text()
    scene_line = next(line for line in text.splitlines() if line.startswith("scene ="))
    for line in ("adaptive_threshold = 0.0\n", 'denoiser = "none"\n'):  # left to the preset
        text = text.replace(line, "")
    job.write_text(text.replace(scene_line, f'scene = "{preset}"'))
    return job


def test_quality_comes_from_the_job_then_the_preset_then_the_default(tmp_path):
    preset = _preset(tmp_path, '[render]\nsamples = 48\ndenoiser = "oidn"\n')
    r = load_job(_job_with(tmp_path, preset, "light_bounces = 6")).render
    assert r["samples"] == 4 and r["quality_from"]["samples"] == "job"  # write_job sets samples = 4
    assert r["denoiser"] == "oidn" and r["quality_from"]["denoiser"] == "preset"
    assert r["light_bounces"] == 6 and r["quality_from"]["light_bounces"] == "job"
    assert r["adaptive_threshold"] == QUALITY_DEFAULTS["adaptive_threshold"]
    assert r["quality_from"]["adaptive_threshold"] == "default"
    job = _job_with(tmp_path, preset)
    job.write_text(job.read_text().replace("samples = 4\n", ""))
    assert load_job(job).render["samples"] == 48


@pytest.mark.parametrize("name", ["volume", "orchard"])
def test_measured_presets_state_their_quality(name):
    """The presets bench/quality.py measured carry a complete [render], so their jobs do not fall back to
    QUALITY_DEFAULTS (canopy and single are not measured yet and do)."""
    q = load_preset(REPO / "scenes" / f"{name}.toml")["render"]
    assert all(q[k] is not None for k in QUALITY_DEFAULTS), q


def test_bad_preset_quality_is_one_line_naming_the_preset(tmp_path, capsys):
    job = _job_with(tmp_path, _preset(tmp_path, "[render]\nsamples = 0\n"))
    assert main(["render", str(job), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "q.toml" in err and "render.samples" in err


# ---------------------------------------------------------------- labels never depend on the RGB settings
SETTINGS = [  # samples, adaptive threshold, denoiser, bounces
    (1, 0.0, "none", 0), (16, 0.0, "oidn", 4), (24, 0.05, "none", 8), (8, 0.02, "oidn-fast", 2)]


@needs_bpy
def test_labels_are_bit_identical_across_quality_settings(tmp_path):
    """A canopy scene under four RGB quality settings: masks, depth and every JSON file byte-identical,
    while the RGB does change (so the settings did reach Cycles)."""
    outs = []
    for i, (s, ad, den, b) in enumerate(SETTINGS):
        extra = f'denoiser = "{den}"\nlight_bounces = {b}\n'
        job = write_job(tmp_path, name=f"q{i}", scenes=1, views=2, width=64, height=48, samples=s, scene="canopy",
                        extra=extra)
        job.write_text(job.read_text().replace("adaptive_threshold = 0.0", f"adaptive_threshold = {ad}"))
        render_job(job, progress=False)
        outs.append(layout.DatasetLayout(load_job(job).out).scene("train_pbr", 0).dir)
    rgbs = []
    for root in outs:
        files = sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file() and p.parts[-2] != "rgb")
        assert files == sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file() and p.parts[-2] != "rgb")
        assert len(files) > 10
        for f in files:  # masks, depth, scene_gt*, scene_camera, the SceneSpec
            assert label_bytes(root / f) == label_bytes(outs[0] / f), f
        rgbs.append(sorted((root / "rgb").iterdir())[0].read_bytes())
    assert len(set(rgbs)) == len(rgbs)
