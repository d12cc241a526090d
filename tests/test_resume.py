"""Safe resumes (issue 25): a folder of another job's scenes is refused (key and both values named, nothing
changed, --force renders them again); processes sharing a folder share the work through claims; the
versions a scene was made with are recorded and a merge of mixed versions is warned about. Raster engine:
no bpy needed, a scene in a fraction of a second."""

import json
import os
import re
import subprocess
import sys
import time

import pytest

from conftest import write_job
from hwangmod.bop import layout
from hwangmod.cli import main
from hwangmod.core.errors import HwangmodError
from hwangmod.farm import bookkeeping as bk
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job

RASTER = 'engine = "raster"\n'


def _job(d, name="r", scenes=3, width=64, height=48, extra=""):
    return write_job(d, name, scenes=scenes, views=1, width=width, height=height, extra=RASTER + extra)


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts}


def test_made_with_records_seed_settings_and_versions(tmp_path):
    job = _job(tmp_path)
    render_job(job, progress=False)
    spec = json.loads((tmp_path / "out-r" / "train_pbr" / "000000" / "scene_spec.json").read_text())
    mw = spec[bk.MADE_WITH]
    assert mw["seed"] == 7 and mw["sampling"]["width"] == 64 and mw["render"]["engine"] == "raster"
    assert {"numpy", "scipy", "trimesh", "python", "hwangmod"} <= set(mw["versions"])
    import numpy

    assert mw["versions"]["numpy"] == numpy.__version__ and mw == bk.made_with(load_job(job))


def test_another_seed_is_refused_with_the_key_and_both_values(tmp_path, capsys):
    job = _job(tmp_path)
    assert main(["render", str(job), "--no-progress"]) == 0
    before = _files(tmp_path / "out-r")
    with pytest.raises(HwangmodError, match=r"seed: 7 there, 1 in this job"):
        render_job(load_job(job, seed=1), progress=False)
    capsys.readouterr()
    assert main(["render", str(job), "--seed", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "000000" in err[0] and "seed: 7 there, 1 in this job" in err[0] and "--force" in err[0]
    assert _files(tmp_path / "out-r") == before  # nothing deleted, nothing rewritten
    # another setting: the image width
    job_w = _job(tmp_path, name="rw", width=80)
    with pytest.raises(HwangmodError, match=r"width: 64 there, 80 in this job"):
        render_job(load_job(job_w, out=tmp_path / "out-r"), progress=False)
    # --force renders them again: the same bytes as a fresh seed-1 render
    assert main(["render", str(job), "--seed", "1", "--force", "--no-progress"]) == 0
    fresh = _job(tmp_path, name="fresh")
    render_job(load_job(fresh, seed=1), progress=False)
    a, b = _files(tmp_path / "out-r"), _files(tmp_path / "out-fresh")
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == [] and a != before
    assert not [p for p in (tmp_path / "out-r" / "train_pbr").iterdir() if p.name.startswith(".tmp-")]


def test_a_scene_without_made_with_is_not_taken_for_complete(tmp_path, capsys):
    job = _job(tmp_path, scenes=2)
    render_job(job, progress=False)
    p = tmp_path / "out-r" / "train_pbr" / "000001" / "scene_spec.json"
    d = json.loads(p.read_text())
    d.pop(bk.MADE_WITH)
    p.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["render", str(job), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "000001" in err and "made_with: 'absent" in err


def test_the_seed_is_checked_up_front(tmp_path, capsys):
    job = _job(tmp_path)
    assert main(["render", str(job), "--seed", "-5", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seed" in err[0] and "-5" in err[0]
    assert not (tmp_path / "out-r").exists()  # nothing written


def _rendered(out: str) -> int:
    m = re.search(r"rendered (\d+) scenes", out)
    assert m, out
    return int(m.group(1))


def test_two_processes_sharing_a_folder_share_the_work(tmp_path):
    """Today both did every scene ("rendered 8 scenes" twice); with claims the counts add up to the job,
    and the dataset is byte-identical to one process's."""
    n = 8
    job = _job(tmp_path, name="two", scenes=n, width=96, height=72)
    cmd = [sys.executable, "-m", "hwangmod", "render", str(job), "--no-progress"]
    ps = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in ps]
    assert [p.returncode for p in ps] == [0, 0], [e[-1500:] for _, e in outs]
    counts = [_rendered(o) for o, _ in outs]
    assert sum(counts) == n, counts
    one = _job(tmp_path, name="one", scenes=n, width=96, height=72)
    render_job(one, progress=False)
    a, b = _files(tmp_path / "out-two"), _files(tmp_path / "out-one")
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
    assert list((tmp_path / "out-two" / ".hwangmod" / "train_pbr" / bk.CLAIMS_DIR).iterdir()) == []


def test_claims_of_live_processes_are_respected_and_dead_ones_taken_over(tmp_path):
    job = _job(tmp_path, scenes=3)
    spec = load_job(job)
    out, split = spec.out, spec.job["split"]
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        claims = bk.state_dir(out, split) / bk.CLAIMS_DIR
        claims.mkdir(parents=True)
        import socket

        for k, pid in ((0, dead.pid), (1, live.pid)):
            (claims / f"{k:06d}.json").write_text(json.dumps({"host": socket.gethostname(), "pid": pid, "time": time.time()}))
        s = render_job(spec, progress=False)
        assert s.scenes_done == 2 and s.scenes_elsewhere == 1 and not s.finalized
        assert "1 in progress in another process" in s.line()
        done = {p.name for p in (out / split).iterdir() if layout.SCENE_DIR_RE.match(p.name)}
        assert done == {"000000", "000002"} and (claims / "000001.json").exists()
        # a claim from another host is taken over only once it is stale
        (claims / "000001.json").write_text(json.dumps({"host": "elsewhere", "pid": 1, "time": 0}))
        assert render_job(spec, progress=False).scenes_elsewhere == 1
        old = time.time() - bk.CLAIM_STALE_S - 10
        os.utime(claims / "000001.json", (old, old))
        s = render_job(spec, progress=False)
        assert s.scenes_done == 1 and s.finalized
    finally:
        live.kill()
        live.wait()


def test_versions_differ_between_records():
    a = {"versions": {"numpy": "1.26.4", "bpy": "5.0.1"}}
    b = {"versions": {"numpy": "1.26.3", "bpy": "5.0.1"}}
    assert bk.versions_differ([a, b, a]) == {"numpy": ["1.26.3", "1.26.4"]} and bk.versions_differ([a, a]) == {}


def test_merge_warns_when_scenes_were_made_with_different_versions(tmp_path, capsys):
    for name in ("a", "b"):
        render_job(_job(tmp_path, name=name, scenes=1), progress=False)
    p = tmp_path / "out-b" / "train_pbr" / "000000" / "scene_spec.json"
    d = json.loads(p.read_text())
    d[bk.MADE_WITH]["versions"]["numpy"] = "1.26.0"
    p.write_text(json.dumps(d))
    assert main(["merge", str(tmp_path / "m1"), str(tmp_path / "out-a"), str(tmp_path / "out-a")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["merge", str(tmp_path / "m2"), str(tmp_path / "out-a"), str(tmp_path / "out-b")]) == 0
    err = capsys.readouterr().err
    assert "different library versions" in err and "numpy 1.26.0, " in err


def test_other_signals_during_a_render_do_not_end_it(tmp_path):
    """The interrupt watcher acts on SIGINT/SIGTERM only: a SIGCHLD (asyncio, dask install handlers for it)
    or SIGUSR1 with a Python handler reaches its handler and the render goes on."""
    import signal

    seen = []
    old = signal.signal(signal.SIGUSR1, lambda *_: seen.append(1))
    try:
        job = _job(tmp_path, scenes=2)

        class Poke:  # a renderer wrapper that signals this process in the middle of a scene
            def __init__(self, inner):
                self.inner = inner

            def build(self, *a):
                return self.inner.build(*a)

            def render_view(self, view):
                os.kill(os.getpid(), signal.SIGUSR1)
                time.sleep(0.05)
                return self.inner.render_view(view)

            def __getattr__(self, name):  # the rest of the Engine contract: the inner engine's
                return getattr(self.inner, name)

        from hwangmod.render import create_engine

        spec = load_job(job)
        s = render_job(spec, progress=False, renderer=Poke(create_engine(spec.render)))
        assert s.scenes_done == 2 and len(seen) == 2
    finally:
        signal.signal(signal.SIGUSR1, old)
