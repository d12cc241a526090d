"""Progress within an image (issue 28 item 4): Cycles' sample counts reach the render progress bar.

Oracles: Cycles' own sample count (the scene's ``cycles.samples``: the hook must end at N/N and never go
back), a second render of the same view without the hook (the pixels must be bit-identical: the hook only
reads), and the bar's arithmetic (whole images + the share of the image in progress) checked on a text
stream. Tiny Cycles renders (64 x 48, 8 samples); skipped without bpy.
"""

import io

import numpy as np
import pytest

from conftest import needs_bpy, write_job
from hwangmod.farm.runner import ImageBar, render_job


def test_image_bar_adds_the_share_of_the_image_in_progress():
    out = io.StringIO()
    bar = ImageBar(4, file=out)
    bar.within(0, 16, 64, "Sample 16/64")
    assert bar.bar.n == pytest.approx(0.25)
    bar.within(1, 32, 64, "Sample 32/64")  # the scene's second view, half done
    assert bar.bar.n == pytest.approx(1.5)
    bar.update(2)  # the runner: the scene's 2 images are written
    assert bar.bar.n == pytest.approx(2.0)
    bar.within(0, 0, 64, "Updating Scene BVH")
    assert bar.bar.n == pytest.approx(2.0)
    bar.within(1, 64, 64, "Finished")
    assert bar.bar.n == pytest.approx(4.0)
    bar.within(3, 64, 64, "Finished")  # never beyond the total
    assert bar.bar.n == pytest.approx(4.0)
    bar.close()
    text = out.getvalue()
    assert "view 1: Sample 32/64" in text and "1.50/4 img" in text


def _engine_and_scene(tmp_path):
    from hwangmod.farm.job import load_job
    from hwangmod.render import create_engine
    from hwangmod.scene.sampler import sample_scene

    job = load_job(write_job(tmp_path, scenes=1, views=1, width=64, height=48, samples=8))
    j = job.job
    assets = job.assets(job.classes())
    scene = sample_scene(job.preset, job.sampling(), assets, 0)
    return create_engine(job.render), scene, assets, j


@needs_bpy
@pytest.mark.render
def test_cycles_reports_increasing_samples_ending_at_n_and_the_pixels_do_not_change(tmp_path):
    engine, scene, assets, _ = _engine_and_scene(tmp_path)
    try:
        engine.build(scene, assets)
        plain = engine.render_view(scene["views"][0])  # no hook
        seen = []
        engine.on_progress = lambda view, done, total, status: seen.append((view, done, total, status))
        engine.build(scene, assets)
        hooked = engine.render_view(scene["views"][0])
    finally:
        engine.on_progress = None
        engine.close()
    samples = [(d, t) for _, d, t, s in seen if s.startswith("Sample")]
    assert samples, seen
    assert all(t == 8 for _, t in samples)
    done = [d for d, _ in samples]
    assert done == sorted(done) and done[-1] == 8  # increasing, ending at N
    assert {v for v, *_ in seen} == {0}  # the first view of the built scene
    assert any("BVH" in s or "Updating" in s for *_, s in seen)  # the stages before sampling show too
    np.testing.assert_array_equal(plain["rgb"], hooked["rgb"])
    np.testing.assert_array_equal(plain["index"], hooked["index"])


@needs_bpy
@pytest.mark.render
def test_no_progress_is_silent_and_progress_shows_samples(tmp_path, capfd):
    job = write_job(tmp_path, name="quiet", scenes=1, views=1, width=64, height=48, samples=8)
    render_job(job, progress=False)
    assert capfd.readouterr().err == ""
    job = write_job(tmp_path, name="shown", scenes=1, views=1, width=64, height=48, samples=8)
    render_job(job, progress=True)
    err = capfd.readouterr().err
    assert "view 0: Sample 8/8" in err and "1.00/1 img" in err
