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


def test_fast_png_decoding_equals_opencv(tmp_path):
    """validate/files.py decode_gray_png (the validator's fast mask reader) gives OpenCV's pixels for the
    PNGs it accepts (hwangmod's masks: filter 0; 16-bit with Up rows) and declines every other PNG and
    every damaged one, which then go to OpenCV and its diagnosis."""
    import cv2

    from hwangmod.bop import images
    from hwangmod.validate.files import decode_gray_png

    rng = np.random.default_rng(0)
    mask = np.zeros((48, 64), bool)
    mask[10:30, 5:40] = rng.random((20, 35)) > 0.3
    ours = images.encode_png_gray(mask.view(np.uint8) * np.uint8(255))
    got = decode_gray_png(ours)
    assert got is not None and got.dtype == np.uint8
    assert np.array_equal(got, cv2.imdecode(np.frombuffer(ours, np.uint8), cv2.IMREAD_UNCHANGED))
    depth = rng.integers(0, 65535, (48, 64)).astype(np.uint16)
    for flags in ([cv2.IMWRITE_PNG_COMPRESSION, 3], [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]):
        ok, enc = cv2.imencode(".png", depth, flags)
        d = decode_gray_png(enc.tobytes())  # None where libpng chose filters other than None / Up
        assert d is None or (d.dtype == np.uint16 and np.array_equal(d, depth))
    ok, rgb = cv2.imencode(".png", np.dstack([mask.view(np.uint8) * 255] * 3))
    assert decode_gray_png(rgb.tobytes()) is None  # 3 channels: not this reader's
    bad = bytearray(ours)
    bad[len(bad) // 2] ^= 0xFF  # a flipped byte inside IDAT: the CRC (or zlib) says no
    assert decode_gray_png(bytes(bad)) is None
    assert decode_gray_png(ours[:-12]) is None  # no IEND


def test_the_c_kernel_leaves_no_temporary_folder(tmp_path):
    """validate --workers 2 builds the C re-raster once, before forking, and removes its folder at exit."""
    import os
    import subprocess

    from hwangmod.validate import zbuffer

    if zbuffer.load() is None:
        pytest.skip(zbuffer.status())
    job = write_job(tmp_path, "k", scenes=2, views=1, width=64, height=48, extra='engine = "raster"\n')
    render_job(job, progress=False)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = ("import tempfile, pathlib; from hwangmod.validate import validate_dataset, zbuffer; "
            f"r = validate_dataset({str(tmp_path / 'out-k')!r}, workers=2); "
            "assert r.findings == [] and r.images_checked == 2, r.findings; "
            "print(zbuffer.status(), len(list(pathlib.Path(tempfile.gettempdir()).glob('hwangmod-zbuffer-*'))))")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "TMPDIR": str(tmp)}, check=True,
                         capture_output=True, text=True).stdout.split()
    assert out[:3] == ["compiled", "C", "kernel"] and out[-1] == "1"  # one build, in the parent
    assert list(tmp.iterdir()) == []  # and gone when it exited
