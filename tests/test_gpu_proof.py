"""bench/gpu_proof.py, the prepared GPU proof (issue 29 item 6): without a GPU it says so in one line and
exits 3; ``--cpu-smoke`` runs the whole pipeline tiny on the CPU and its e2e report has exactly the keys
of a plain CPU ``hwangmod e2e`` report (run here, independently of the script); the real GPU run is a
CUDA test that skips where torch has no CUDA."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "bench" / "gpu_proof.py"
HWANGMOD = Path(sys.executable).with_name("hwangmod")
sys.path.insert(0, str(REPO / "bench"))
import gpu_proof  # noqa: E402

# deep key-path comparison skips values whose keys are the data's own (per-class tables, confusion, seeds)
DATA_KEYED = ("single_accuracy", "ripeness_confusion", "single_bop19", "multi_bop19", "variants", "seeds")


def _run(*args, env=None):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, **(env or {})}, timeout=600)


def _paths(d: dict, prefix="") -> set[str]:
    """Every key path of a nested dict (lists are leaves), except below :data:`DATA_KEYED`."""
    out = set()
    for k, v in d.items():
        out.add(prefix + k)
        if isinstance(v, dict) and k not in DATA_KEYED:
            out |= _paths(v, prefix + k + ".")
    return out


def test_no_gpu_is_one_line_and_exit_3(tmp_path):
    # CUDA_VISIBLE_DEVICES="" hides any GPU from torch, so this holds on a GPU machine too
    p = _run("--out", tmp_path / "proof", env={"CUDA_VISIBLE_DEVICES": ""})
    assert p.returncode == gpu_proof.EXIT_NO_GPU == 3, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gpu_proof: no CUDA GPU here") and "--cpu-smoke" in lines[0]
    assert not p.stderr.strip() and not (tmp_path / "proof").exists()  # nothing run, nothing written


def test_bad_input_is_one_line(tmp_path):
    p = _run("--out", tmp_path / "proof", "--cpu-smoke", "--reference", tmp_path / "missing.json")
    assert p.returncode == gpu_proof.EXIT_INPUT and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == [f"gpu_proof: error: {tmp_path / 'missing.json'}: no such report (--reference)"]
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("a user's file")
    p = _run("--out", tmp_path / "mine", "--cpu-smoke")
    assert p.returncode == gpu_proof.EXIT_INPUT and "not a gpu_proof folder" in p.stderr
    assert (tmp_path / "mine" / "keep.txt").exists()  # a folder the script did not make is never emptied


def test_key_diff_finds_missing_and_extra_keys():
    ref = {"a": 1, "cpu_s": {"render": 1, "train": 2}, "stem_axis_err_deg": {"median": 1}, "x": {"q": 1}}
    rep = {"a": 1, "b": 2, "cpu_s": {"render": 1}, "stem_axis_err_deg": {"median": 1, "p90": 2}, "x": {"r": 1}}
    d = gpu_proof.key_diff(rep, ref)
    # x is not one of NESTED: its inner keys are the data's, not compared
    assert d == {"missing": ["cpu_s.train"], "extra": ["b", "stem_axis_err_deg.p90"]}
    assert gpu_proof.key_diff(ref, ref) == {"missing": [], "extra": []}


def test_paper_adds_is_pooled_over_instances():
    # 3 of 4 ripe and 0 of 1 unripe pass: 60 % pooled (the class mean would be 37.5 %)
    acc = {"ripe": {"ADD-S": 75.0, "instances": 4}, "unripe": {"ADD-S": 0.0, "instances": 1},
           "mean": {"ADD-S": 37.5, "instances": 5}}
    assert gpu_proof.pooled_adds(acc) == {"ADD-S@10%": 60.0, "instances": 5}
    assert gpu_proof.pooled_adds({}) == {"ADD-S@10%": 0.0, "instances": 0}


def test_render_summary_line_is_parsed_with_a_gpu_name():
    line = ("rendered 1 scenes (2 images) in 3.5 s (2057 images/h, on OPTIX (NVIDIA H100 80GB HBM3)), "
            "skipped 0 complete -> out/probe/train_pbr")
    assert gpu_proof.parse_render(line) == {"scenes": 1, "images": 2, "seconds": 3.5, "s_per_image": 1.75,
                                            "device": "OPTIX (NVIDIA H100 80GB HBM3)"}
    assert gpu_proof.parse_render(line.replace(", on OPTIX (NVIDIA H100 80GB HBM3)", ""))["device"] == ""


def test_phase_limit_stops_a_command(tmp_path):
    ph = gpu_proof.Phases(limit_s=600, smoke=True)
    ph.attach(tmp_path)
    gpu_proof.LIMITS["sleepy"] = (1, 1)
    try:
        r = ph.run("sleepy", [sys.executable, "-c", "import time; time.sleep(30)"])
    finally:
        del gpu_proof.LIMITS["sleepy"]
    assert r["status"] == "timeout" and "ran past its 1 s limit" in r["message"] and r["wall_s"] < 10
    r = ph.run("gpu_check", [sys.executable, "-c", "import sys; print('x', file=sys.stderr); sys.exit(7)"])
    assert r["status"] == "failed" and r["message"] == "gpu_check: exit 7: x" and (tmp_path / "gpu_check.err").read_text() == "x\n"


@pytest.mark.slow
def test_cpu_smoke_runs_end_to_end_with_the_cpu_reports_keys(tmp_path):
    # a plain CPU hwangmod e2e, run here (not by the script): the report whose keys the proof's must have
    ref = tmp_path / "plain"
    p = subprocess.run([str(HWANGMOD), "e2e", "--out", ref, "--engine", "raster", "--preset", "volume", "--scenes", "1",
                        "--steps", "1", "--threads", "1", "--device", "cpu", "--json"], capture_output=True, text=True,
                       cwd=REPO, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    plain = json.loads((ref / "report.json").read_text())
    out = tmp_path / "proof"
    p = _run("--out", out, "--cpu-smoke", "--reference", ref / "report.json")
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["ok"] and s["exit_code"] == 0 and s["mode"] == "cpu-smoke"
    assert set(s["e2e_report"]) == set(plain) and _paths(s["e2e_report"]) == _paths(plain)
    assert s["keys"] == {"reference": str(ref / "report.json"), "missing": [], "extra": []}
    for k in ("stem_axis_err_deg", "t_err_mm", "populations", "cpu_s", "load_average", "device"):
        assert k in s["e2e_report"]
    assert s["e2e_report"]["device"] == "cpu" and s["e2e_report"]["steps"] == 2
    assert all(v["status"] == "ok" for v in s["phases"].values()) and "cpu_reference" not in s["phases"]
    pa = s["paper"]
    assert pa["device"] == "cpu" and max(pa["network_input"]) == 96 and pa["held_out_images"] > 0
    for part in ("test-single", "test-multi"):
        assert {"median", "p90", "within_15"} <= set(pa[part]["stem_axis_err_deg"])
        rgb = list((out / "e2e" / part / "test").glob("*/rgb/*"))  # every test image predicted, counted on disk
        assert pa[part]["images"] == len(rgb) > 0
    assert s["render_probe"]["images"] == 2
    # the whole smoke's CPU seconds, per phase from wait4: what CI pays (recorded, not a time assertion)
    assert s["cpu_s"]["total"] > 0 and "phase" in p.stdout and "checks:" in p.stdout


@pytest.mark.slow
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (torch sees none)")
def test_gpu_proof_on_cuda(tmp_path):
    # a shortened real run: CUDA training, Cycles on the GPU, the CPU report's keys
    p = _run("--out", tmp_path / "proof", "--scenes", 4, "--steps", 50, "--paper-budget-min", 0.2,
             "--results", tmp_path / "gpu_proof.json")
    s = json.loads((tmp_path / "proof" / "summary.json").read_text())
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert s["e2e_report"]["device"] == "cuda" and s["paper"]["device"] == "cuda"
    assert s["render_probe"]["device"].split()[0] in ("OPTIX", "CUDA")
    assert s["keys"]["missing"] == [] and s["keys"]["extra"] == []
