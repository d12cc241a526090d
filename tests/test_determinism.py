"""Machine-independent bytes (issue 25): hwangmod.core.exact against numpy, and the sampler and a raster-engine
dataset byte-identical whichever BLAS kernel, numpy SIMD dispatch or glibc libm variant a CPU picks.

A fresh machine with another CPU resolved OpenBLAS's kernel (and numpy's AVX-512 ``sin``/``exp``/``power``,
glibc's FMA ``sin``/``cos``) differently, and every scene moved by a last bit. Here each variant is forced in
a subprocess through the libraries' own switches (``OPENBLAS_CORETYPE``, ``NPY_DISABLE_CPU_FEATURES``,
``GLIBC_TUNABLES``), so the test sees on one machine what different machines would do."""

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO
from hwangmod.core import exact

X86 = platform.machine() in ("x86_64", "AMD64")


def _ulp(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.spacing(np.maximum(np.abs(b), 1e-300))))


# ---------------------------------------------------------------- exact.py against numpy / math
def test_transcendentals_within_a_few_ulp():
    rng = np.random.default_rng(0)
    for lim in (1.0, 10.0, 1e4):
        x = rng.uniform(-lim, lim, 50000)
        assert _ulp(exact.sin(x), np.sin(x)) <= 2 and _ulp(exact.cos(x), np.cos(x)) <= 2
    y, x = rng.normal(size=(2, 50000)) * 10
    assert _ulp(exact.arctan2(y, x), np.arctan2(y, x)) <= 4
    u = rng.uniform(-1, 1, 50000)
    assert _ulp(exact.arccos(u), np.arccos(u)) <= 4 and _ulp(exact.arcsin(u), np.arcsin(u)) <= 4
    x = rng.uniform(-700, 700, 50000)
    assert _ulp(exact.exp(x), np.exp(x)) <= 2
    p = np.exp(rng.uniform(-700, 700, 50000))
    assert _ulp(exact.log(p), np.log(p)) <= 2
    b = rng.uniform(0, 3, 50000)
    assert _ulp(exact.power(b, 0.85), b ** 0.85) <= 16 and np.array_equal(exact.power(b, 3), b * b * b)
    assert exact.power(0.0, 0.8) == 0.0 and exact.power(b, 0.5).tolist() == np.sqrt(b).tolist()


def test_quadrants_and_scalars():
    for yy, xx in ((1, 1), (1, -1), (-1, -1), (-1, 1), (0, 1), (0, -1), (1, 0), (-1, 0)):
        assert exact.arctan2(float(yy), float(xx)) == pytest.approx(np.arctan2(yy, xx), abs=1e-15)
    assert isinstance(exact.sin(0.5), float) and exact.sin(np.array([0.5])).shape == (1,)
    assert exact.cos(np.zeros((2, 3))).shape == (2, 3) and exact.arctan2(np.ones(4), 1.0).shape == (4,)
    assert exact.degrees(exact.radians(30.0)) == pytest.approx(30.0, abs=1e-13)


def test_products_match_matmul():
    rng = np.random.default_rng(1)
    A, B, v = rng.normal(size=(6, 3, 3)), rng.normal(size=(6, 3, 5)), rng.normal(size=3)
    assert np.allclose(exact.mm(A, B), A @ B, rtol=0, atol=1e-14)
    assert np.allclose(exact.mm(A[0], v), A[0] @ v, rtol=0, atol=1e-14)
    assert np.allclose(exact.mm(v, A), v @ A, rtol=0, atol=1e-14)
    P = rng.normal(size=(100, 3))
    assert np.allclose(exact.mm(P, A[0].T), P @ A[0].T, rtol=0, atol=1e-14)
    assert exact.dot([1, 2, 3], [4, 5, 6]) == 32.0 and exact.norm([3.0, 4.0]) == 5.0
    assert np.allclose(exact.norm(P, axis=1, keepdims=True), np.linalg.norm(P, axis=1, keepdims=True), atol=1e-14)
    assert np.array_equal(exact.cross(P[:10], P[10:20]), np.cross(P[:10], P[10:20]))
    with pytest.raises(ValueError, match="align"):
        exact.mm(A[0], B[0].T)


def test_rotations_are_rotations_and_match_scipy():
    from scipy.spatial.transform import Rotation

    from hwangmod.core.geometry import is_rotation, random_rotation, rot_about

    R = random_rotation(np.random.default_rng(4), 50)
    ref = Rotation.random(50, random_state=np.random.default_rng(4)).as_matrix()
    assert np.abs(R - ref).max() < 1e-14 and all(is_rotation(r, 1e-12) for r in R)
    assert np.abs(rot_about([0, 1, 1], 0.7) - Rotation.from_rotvec(np.array([0, 1, 1]) / np.sqrt(2) * 0.7).as_matrix()).max() < 1e-15


# ---------------------------------------------------------------- the same bytes under every variant
def _variants():
    """Environments that pick another code path on this machine (each must give the same bytes)."""
    out = {"default": {}}
    if not X86:
        return out
    out["openblas-nehalem"] = {"OPENBLAS_CORETYPE": "Nehalem"}  # SSE kernels: every x86-64 CPU runs them
    try:
        from numpy.core._multiarray_umath import __cpu_baseline__, __cpu_features__
    except ImportError:  # numpy 2
        from numpy._core._multiarray_umath import __cpu_baseline__, __cpu_features__
    extra = [f for f, on in __cpu_features__.items() if on and f not in __cpu_baseline__]
    if extra:
        out["numpy-baseline-simd"] = {"NPY_DISABLE_CPU_FEATURES": " ".join(extra)}
    out["glibc-no-fma"] = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F", "OPENBLAS_CORETYPE": "Sandybridge"
                           if __cpu_features__.get("AVX") else "Nehalem"}
    return out


WORKER = r"""
import hashlib, json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from conftest import write_job
from hwangmod.farm.job import load_job
from hwangmod.scene.assets import load_assets
from hwangmod.scene.sampler import sample_scene
from hwangmod.scene.spec import spec_to_plain
d, mode = Path(sys.argv[2]), sys.argv[3]
if mode == "scenes":
    out = {}
    for preset, n in (("volume", 3), ("canopy", 2), ("single", 2), ("orchard", 1)):
        job = load_job(write_job(d, name=preset, scene=preset))
        assets = load_assets(job.job["models"], job.job["occluders"], [1, 2])
        for k in range(n):
            out[f"{preset}-{k}"] = hashlib.sha256(json.dumps(spec_to_plain(sample_scene(
                job.preset, job.sampling(), assets, k)), sort_keys=True).encode()).hexdigest()
    print(json.dumps(out))
else:
    from hwangmod.farm.runner import render_job
    job = write_job(d, name="r", scenes=2, views=2, width=64, height=48, scene=mode,
                    extra='engine = "raster"\n')
    render_job(job, progress=False)
    root = d / "out-r"
    skip = ("render_log", "done", "progress", "timing", "failed", "job.json", "claims")
    print(json.dumps({str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                      for p in sorted(root.rglob("*")) if p.is_file() and not any(s in str(p) for s in skip)}))
"""


def _run(tmp_path, name, env_extra, mode):
    d = tmp_path / f"{name}-{mode}"
    d.mkdir()
    env = {**os.environ, **env_extra}
    r = subprocess.run([sys.executable, "-c", WORKER, str(REPO / "tests"), str(d), mode], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (name, r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_scenes_identical_across_blas_simd_and_libm_variants(tmp_path):
    variants = _variants()
    if len(variants) < 2:
        pytest.skip("no alternative BLAS/SIMD code path to force on this machine")
    ref = _run(tmp_path, "default", {}, "scenes")
    for name, env in variants.items():
        if name != "default":
            got = _run(tmp_path, name, env, "scenes")
            assert got == ref, (name, [k for k in ref if got.get(k) != ref[k]])


@pytest.mark.slow
def test_raster_dataset_bytes_identical_across_variants(tmp_path):
    """Poses, masks, gt_info, COCO, depth and the raster RGB: byte for byte under the most different variant."""
    variants = _variants()
    if len(variants) < 2:
        pytest.skip("no alternative BLAS/SIMD code path to force on this machine")
    name = "glibc-no-fma" if "glibc-no-fma" in variants else sorted(variants)[-1]
    env = {**variants[name], **variants.get("numpy-baseline-simd", {})}
    a, b = _run(tmp_path, "default", {}, "canopy"), _run(tmp_path, name, env, "canopy")
    assert a.keys() == b.keys() and any(k.endswith("scene_gt.json") for k in a)
    assert [k for k in a if a[k] != b[k]] == []
