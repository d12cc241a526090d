"""bench/peers.py without BlenderProc: one line saying why, exit 0 (CI never needs the peer); its
equal-quality rule is bench/quality.py's."""

import os
import stat
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _bench(peers: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "bench" / "peers.py"), "--peers", str(peers)],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(REPO)))


def test_skips_without_blenderproc(tmp_path):
    p = _bench(tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"bench/peers.py: skipped: no BlenderProc checkout at {tmp_path / 'BlenderProc'}"]
    assert "Traceback" not in p.stderr


def test_skips_without_the_peer_venv_or_a_working_bpy(tmp_path):
    (tmp_path / "BlenderProc" / "blenderproc").mkdir(parents=True)
    (tmp_path / "BlenderProc" / "blenderproc" / "__init__.py").write_text("")
    p = _bench(tmp_path)
    assert p.returncode == 0 and len(p.stdout.splitlines()) == 1, p.stdout + p.stderr
    assert p.stdout.startswith(f"bench/peers.py: skipped: no peer venv at {tmp_path / 'venv'}")
    py = tmp_path / "venv" / "bin" / "python"  # a venv whose bpy is missing
    py.parent.mkdir(parents=True)
    py.write_text("#!/bin/sh\necho \"ModuleNotFoundError: No module named 'bpy'\" >&2\nexit 1\n")
    py.chmod(py.stat().st_mode | stat.S_IEXEC)
    p = _bench(tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"bench/peers.py: skipped: BlenderProc does not import in {tmp_path / 'venv'}: "
                                     "ModuleNotFoundError: No module named 'bpy'"]


def test_equal_quality_is_the_cheapest_grid_setting_reaching_35_db():
    sys.path.insert(0, str(REPO / "bench"))
    import peers

    grid = [{"spp": 8, "psnr_fruit": 33.0}, {"spp": 16, "psnr_fruit": 35.2}, {"spp": 32, "psnr_fruit": 37.0},
            {"spp": 64, "psnr_fruit": 34.9}]  # a noisy grid: 64 spp dips below, 16 is still the cheapest
    assert peers.cheapest_spp(grid) == 16
    assert peers.cheapest_spp([{"spp": 8, "psnr_fruit": 30.0}]) is None
