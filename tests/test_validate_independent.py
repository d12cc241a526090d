"""validate's re-raster is its own: its camera (validate/spans.py ``project``) is not the writer's
(hwangmod.core.geometry.project_cam), so a wrong projection in the writer is flagged instead of moving the
written masks and the checker's expectation together."""

import sys

import numpy as np
import pytest

from conftest import write_job
from hwangmod.core import geometry
from hwangmod.farm.runner import render_job
from hwangmod.validate import validate_dataset
from hwangmod.validate.spans import project, to_camera

SHIFT_PX = 2.0  # beyond the re-raster's 1 px edge tolerance


def test_own_projection_is_the_pinhole_of_geometry():
    """Same convention as the writer's (OpenCV pixel centres, skew), computed separately."""
    rng = np.random.default_rng(3)
    K = np.array([[615.0, 0.7, 319.5], [0.0, 611.0, 239.5], [0.0, 0.0, 1.0]])
    pts = rng.uniform([-100, -80, 200], [100, 80, 900], (500, 3))
    R = geometry.rot_about([1, 2, 3], 0.4)
    t = np.array([5.0, -7.0, 30.0])
    uv, z = project(K, to_camera(R, t, pts))
    ref_uv, ref_z = geometry.project_cam(K, geometry.transform(R, t, pts))
    assert np.abs(uv - ref_uv).max() < 1e-9 and np.abs(z - ref_z).max() < 1e-9
    # by hand: a point on the optical axis lands on the principal point
    uv0, _ = project(K, np.array([[0.0, 0.0, 500.0]]))
    assert np.allclose(uv0, [[319.5, 239.5]])


def _shifted(f):
    def project_cam(K, pts):
        uv, z = f(K, pts)
        return uv + np.array([SHIFT_PX, 0.0]), z
    return project_cam


@pytest.fixture
def writer_projection_shifted(monkeypatch):
    """geometry.project_cam shifted by SHIFT_PX in u, everywhere it is bound in hwangmod (the writer's
    rasteriser, boxes, the sampler): if the validator still used it, its re-raster would move too."""
    orig = geometry.project_cam
    bad = _shifted(orig)
    for name, mod in list(sys.modules.items()):
        if name.startswith("hwangmod") and getattr(mod, "project_cam", None) is orig:
            monkeypatch.setattr(mod, "project_cam", bad)
    return bad


def test_a_wrong_writer_projection_is_flagged(tmp_path, writer_projection_shifted):
    job = write_job(tmp_path, "shift", scenes=1, views=2, width=128, height=96, extra='engine = "raster"\n')
    render_job(job, progress=False)
    from hwangmod.core import raster

    assert raster.project_cam is writer_projection_shifted  # the writer did use the shifted camera
    rep = validate_dataset(tmp_path / "out-shift")  # still patched: a bug in the writer looks like this
    msgs = [f.message for f in rep.findings if f.severity == "error"]
    assert any("differs from the model re-rasterised at the GT pose" in m for m in msgs), msgs
