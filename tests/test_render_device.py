"""``[render] device`` (issue 19, item 1): the CPU on request, ``auto`` = OptiX, then CUDA, else the CPU, a
named GPU that is absent is one clear error; the GPU render runs only where Cycles finds one."""

import importlib.util

import numpy as np
import pytest

from conftest import needs_bpy, write_job
from hwangmod.bop import images, layout
from hwangmod.cli import main
from hwangmod.farm.runner import render_job

pytestmark = [needs_bpy, pytest.mark.render, pytest.mark.slow]


def _gpu_kind():
    """'OPTIX' or 'CUDA' when Cycles sees such a GPU here, else None (checked in a bpy process of its own)."""
    if importlib.util.find_spec("bpy") is None:
        return None
    import subprocess
    import sys

    code = ("from hwangmod.render.device import select_device; import bpy; "
            "print(select_device(bpy, 'auto').split()[0])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    kind = r.stdout.strip().splitlines()[-1] if r.returncode == 0 and r.stdout.strip() else "CPU"
    return None if kind == "CPU" else kind


GPU = _gpu_kind()


def _job(tmp_path, name, device):
    return write_job(tmp_path, name, scenes=1, views=1, width=64, height=48, samples=2, scene="single",
                     extra=f'device = "{device}"\nthreads = 1\n')


def _labels(root):
    sl = layout.DatasetLayout(root).scene("train_pbr", 0)
    return images.load_depth_raw(sl.depth(0)), images.load_mask(sl.mask_visib(0, 0))


def test_cpu_on_request_and_auto_falls_back_to_the_cpu(tmp_path, capsys):
    s = render_job(_job(tmp_path, "cpu", "cpu"), progress=False)
    assert s.device == "CPU" and "on CPU" in s.line()
    if GPU is None:
        a = render_job(_job(tmp_path, "auto", "auto"), progress=False)
        assert a.device == "CPU"
        for x, y in zip(_labels(tmp_path / "out-cpu"), _labels(tmp_path / "out-auto")):
            assert np.array_equal(x, y)


@pytest.mark.skipif(GPU is not None, reason="this machine has a GPU Cycles can use")
@pytest.mark.parametrize("device", ["cuda", "optix"])
def test_a_named_gpu_that_is_absent_is_one_clear_error(tmp_path, capsys, device):
    assert main(["render", str(_job(tmp_path, device, device)), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hwangmod: error:") and f"no {device.upper()} GPU" in err and "\n" not in err


@pytest.mark.skipif(GPU is None, reason="no CUDA/OptiX GPU that Cycles can use on this machine")
def test_gpu_render_has_the_cpu_labels(tmp_path):
    s = render_job(_job(tmp_path, "gpu", GPU.lower()), progress=False)
    assert s.device.startswith(GPU)
    render_job(_job(tmp_path, "cpu", "cpu"), progress=False)
    d_gpu, m_gpu = _labels(tmp_path / "out-gpu")
    d_cpu, m_cpu = _labels(tmp_path / "out-cpu")
    assert (m_gpu != m_cpu).mean() < 1e-3 and np.abs(d_gpu.astype(int) - d_cpu.astype(int)).max() <= 1
