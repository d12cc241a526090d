"""Cycles: determinism of every dataset byte (RGB included, JPEG and PNG) and kill -9 inside scenes.

The oracle of each test is a second, independent render of the same job: inline in this process, in
worker processes of the local executor, with another thread count, or pieced together by a run that was
killed several times and resumed. Every file is compared byte for byte (only ``.hwangmod/``, the render
book-keeping with timings and pids, is left out). The float Combined pass is also compared bit for bit,
so a difference that JPEG quantisation could hide is still seen. Tiny images (128 x 96, 4 samples).
"""

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import needs_bpy, write_job
from hwangmod.bop import layout
from hwangmod.cli import main
from hwangmod.farm.bookkeeping import RUNNING_DIR, TMP_PREFIX, marker_path, read_marker, state_dir
from hwangmod.farm.executors import JobArgs, run_local
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job
from hwangmod.farm.status import job_status
from hwangmod.validate import validate_dataset

pytestmark = [needs_bpy, pytest.mark.render, pytest.mark.slow]

SCENES, VIEWS, SPLIT = 4, 2, "train_pbr"
IMAGE = {"width": 128, "height": 96, "samples": 4}


def _job(d, name, split=SPLIT, scenes=SCENES, extra=""):
    p = write_job(d, name, scenes=scenes, views=VIEWS, extra="light_bounces = 2\n" + extra, **IMAGE)
    if split != SPLIT:
        p.write_text(p.read_text().replace("[job]\n", f'[job]\nsplit = "{split}"\n', 1))
    return p


def _files(root):
    """Every file of the dataset except the render book-keeping (timings and pids differ by design)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts}


def _differences(a: dict, b: dict) -> list[str]:
    return sorted(set(a) ^ set(b)) + [k for k in sorted(set(a) & set(b)) if a[k] != b[k]]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted inline render (this process, Cycles' default thread count)."""
    d = tmp_path_factory.mktemp("cycles_farm")
    s = render_job(_job(d, "ref"), progress=False)
    assert s.scenes_done == SCENES and s.finalized
    files = _files(d / "out-ref")
    assert sum(k.endswith(".jpg") for k in files) == SCENES * VIEWS
    return d / "out-ref", files


def test_local_executor_gives_the_inline_bytes_rgb_included(reference, tmp_path):
    """Two worker processes (shards 0/2 and 1/2), each its own fresh Blender."""
    _, ref = reference
    s = run_local(JobArgs(str(_job(tmp_path, "loc"))), workers=2, progress=False)
    assert s.scenes_done == SCENES and s.finalized
    assert _differences(_files(tmp_path / "out-loc"), ref) == []


def test_png_split_inline_and_one_thread_subprocess_identical(tmp_path):
    """A non-pbr split writes PNG RGB; a fresh process with render.threads = 1 gives the same bytes."""
    a = render_job(_job(tmp_path, "pa", split="test", scenes=1), progress=False)
    job_b = _job(tmp_path, "pb", split="test", scenes=1, extra="threads = 1\n")
    r = subprocess.run([sys.executable, "-m", "hwangmod", "render", str(job_b), "--no-progress"], capture_output=True)
    assert a.finalized and r.returncode == 0, r.stderr.decode()[-2000:]
    fa, fb = _files(tmp_path / "out-pa"), _files(tmp_path / "out-pb")
    assert sum(k.startswith("test/000000/rgb/") and k.endswith(".png") for k in fa) == VIEWS
    assert _differences(fa, fb) == []


def _combined(renderer) -> np.ndarray:
    """The float32 Combined pass of the renderer's last view, straight from its RGB render's EXR."""
    import OpenEXR

    with OpenEXR.File(str(Path(renderer._tmp.name) / "rgb.exr"), separate_channels=True) as f:
        chans = {n: c.pixels for part in f.parts for n, c in part.channels.items()}
    return np.stack([chans[f"ViewLayer.Combined.{c}"] for c in "RGBA"], -1)


def test_float_combined_pass_bit_identical_across_thread_counts(tmp_path):
    """Below the 8-bit encoding: the linear float RGB of one view, 1 thread vs 2, is equal bit for bit."""
    from hwangmod.render.blender import BlenderRenderer
    from hwangmod.scene.sampler import sample_scene

    spec = load_job(_job(tmp_path, "f", scenes=1))
    assets = spec.assets()
    scene = sample_scene(spec.preset, spec.sampling(), assets, 0)
    out = []
    for threads in (1, 2):
        r = BlenderRenderer({**spec.render, "threads": threads})
        r.build(scene, assets)
        passes = r.render_view(scene["views"][1])
        out.append((_combined(r), passes))
    (c1, p1), (c2, p2) = out
    assert c1.dtype == np.float32 and c1.shape[:2] == (IMAGE["height"], IMAGE["width"]) and c1.std() > 0.01
    assert c1.tobytes() == c2.tobytes()
    for k in ("rgb", "depth_mm", "index"):
        np.testing.assert_array_equal(p1[k], p2[k])


# ------------------------------------------------------------------------------------------- kill -9
def _scene_tmp(split_dir, k, pid):
    return split_dir / f"{TMP_PREFIX}{layout.scene_name(k)}-{pid}"


def _position(stage, view) -> int:
    """Order of a scene's stages in the progress marker: sample, build, render view 0..V-1, write, done."""
    return {"sample": 0, "build": 1, "render": 2 + (view or 0), "write": 2 + VIEWS, "done": 3 + VIEWS}[stage]


def _reached(target, split_dir, marker, k, pid) -> bool:
    """Is the process at its kill moment? ``("build"|"render", view)``: the progress marker says so;
    ``("write", None)``: its temporary scene folder holds at least one written image (not yet renamed).
    A process seen past its moment (a later stage or scene) is killed at once too."""
    stage, view = target
    if stage == "write":
        tmp = _scene_tmp(split_dir, k, pid)
        if tmp.is_dir() and any(p.suffix in (".png", ".jpg") for p in tmp.rglob("*")):
            return True
    rec = read_marker(marker)
    if rec is None or rec["scene"] < k:
        return False
    return rec["scene"] > k or _position(rec["stage"], rec["view"]) >= _position(stage, view) + (stage == "write")


def _complete(split_dir) -> set:
    return {int(d.name) for d in split_dir.iterdir() if layout.SCENE_DIR_RE.match(d.name)} if split_dir.is_dir() else set()


def test_kill_minus_9_inside_cycles_scenes_then_resume(reference, tmp_path):
    _, ref = reference
    job = _job(tmp_path, "kill")
    out = tmp_path / "out-kill"
    split_dir = out / SPLIT
    rng = random.Random(15)
    targets = [("build", None), ("render", 0), ("render", 1), ("write", None)]
    # mid-render and mid-write always, one more at random; inside the run's first or second scene (once
    # at least in the second, so a run that finished a scene is killed too); spares if a kill misses
    plan = rng.sample([("write", None), ("render", rng.randrange(VIEWS)), rng.choice(targets)], 3) + targets
    nths = rng.sample([0, 1, rng.randrange(2)], 3) + [0] * len(targets)
    kills = []
    for target, nth in zip(plan, nths):
        before = _complete(split_dir)
        todo = [k for k in range(SCENES) if k not in before]
        if len(kills) >= 3 or len(todo) < 2:
            break
        delay = rng.uniform(0.0, 0.08)
        k = todo[nth]  # the run renders its remaining scenes in order: kill inside its first or second one
        p = subprocess.Popen([sys.executable, "-m", "hwangmod", "render", str(job), "--no-progress"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        marker = marker_path(out, SPLIT, p.pid)
        t0 = time.time()
        while p.poll() is None and time.time() - t0 < 60 and not _reached(target, split_dir, marker, k, p.pid):
            time.sleep(0.001)
        if target[0] != "write":
            time.sleep(delay)
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
        p.wait()
        died = read_marker(marker)  # the marker a killed run leaves is where it died
        if p.returncode != -signal.SIGKILL or died is None or died["stage"] == "done":
            continue
        after = _complete(split_dir)
        # what the crash lost: only the scene it was inside; the scenes it finished before are complete
        assert before <= after and set(todo[:todo.index(died["scene"])]) <= after, (before, after, died)
        lost = died["scene"] not in after
        assert lost or died["stage"] == "write", died  # a scene is complete only after its write stage
        kills.append((target, died["scene"], died["stage"], died["view"], lost))
    print(f"kills (target, scene, stage at death, view, scene lost): {kills}")  # shown on failure or with -s
    assert len(kills) >= 3 and len({t for t, *_ in kills}) >= 2, f"too few kills landed inside a scene: {kills}"
    assert any(stage == "render" for _, _, stage, _, _ in kills)
    assert main(["render", str(job), "--no-progress"]) == 0
    leftovers = [str(p.relative_to(out)) for p in out.rglob("*") if TMP_PREFIX in p.name]
    assert leftovers == [] and not any((state_dir(out, SPLIT) / RUNNING_DIR).iterdir())
    assert _differences(_files(out), ref) == []
    assert validate_dataset(out).findings == []
    assert main(["validate", str(out)]) == 0
    st = job_status(job)
    assert st["scenes_done"] == SCENES and st["finalized"] and not st["failed"] and not st["in_progress"]


# ---------------------------------------------------------------- Ctrl-C and SIGTERM (issue 25)
def _interrupt_inside_render(job, out, sig):
    """Start a render, send ``sig`` once its progress marker says it is rendering a view, and return
    (exit code, seconds from the signal to the exit, stderr)."""
    p = subprocess.Popen([sys.executable, "-m", "hwangmod", "render", str(job), "--no-progress"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    marker = marker_path(out, SPLIT, p.pid)
    t0 = time.time()
    while p.poll() is None and time.time() - t0 < 120:
        rec = read_marker(marker)
        if rec is not None and rec["stage"] == "render":
            break
        time.sleep(0.002)
    assert p.poll() is None, "the render ended before it reached a view"
    p.send_signal(sig)
    t_sig = time.time()
    try:
        _, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        _, err = p.communicate()
        pytest.fail(f"{sig.name} did not stop the render within 30 s: {err[-1500:]}")
    return p.returncode, time.time() - t_sig, err


def test_ctrl_c_and_sigterm_stop_a_cycles_render_then_resume_to_the_same_bytes(reference, tmp_path):
    _, ref = reference
    job = _job(tmp_path, "sig")
    out = tmp_path / "out-sig"
    for sig, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        rc, seconds, err = _interrupt_inside_render(job, out, sig)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == code and seconds < 10, (sig, rc, seconds, err[-1500:])
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-1500:]
        assert len(lines) == 1 and lines[0].startswith(f"hwangmod: {sig.name}: interrupted in scene "), lines
    assert len(_complete(out / SPLIT)) < SCENES  # something was left for the resume
    assert main(["render", str(job), "--no-progress"]) == 0
    assert [str(p) for p in out.rglob("*") if TMP_PREFIX in p.name] == []
    assert _differences(_files(out), ref) == []


@pytest.mark.parametrize("denoiser", ["oidn", "oidn-balanced"])
def test_denoised_renders_are_deterministic(tmp_path, denoiser):
    """The presets' denoisers (OIDN, OIDN balanced): inline and a one-thread subprocess give the same bytes."""
    extra = f'denoiser = "{denoiser}"\n'
    a = render_job(_job(tmp_path, "da", scenes=1, extra=extra), progress=False)
    job_b = _job(tmp_path, "db", scenes=1, extra=extra + "threads = 1\n")
    r = subprocess.run([sys.executable, "-m", "hwangmod", "render", str(job_b), "--no-progress"], capture_output=True)
    assert a.finalized and r.returncode == 0, r.stderr.decode()[-2000:]
    fa, fb = _files(tmp_path / "out-da"), _files(tmp_path / "out-db")
    assert sum(k.endswith(".jpg") for k in fa) == VIEWS and _differences(fa, fb) == []
    plain = render_job(_job(tmp_path, "dn", scenes=1), progress=False)  # the denoiser did change the RGB
    fn = _files(tmp_path / "out-dn")
    assert plain.finalized and any(fa[k] != fn[k] for k in fa if k.endswith(".jpg"))
