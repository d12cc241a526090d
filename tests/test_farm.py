"""Farm: shards, kill -9 and resume, local and Dask executors, env-var shards, status, merge.

All renders use the bpy-free raster engine (same sampler, annotator and writer as Cycles), so the
determinism claims are tested on every file the writer makes, including RGB, in seconds. The tests that
start worker processes or a Dask cluster are marked ``slow``.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from conftest import write_job
from hwangmod.bop import layout
from hwangmod.cli import main
from hwangmod.farm.bookkeeping import marker_path, read_marker
from hwangmod.farm.executors import JobArgs, run_dask, run_local
from hwangmod.farm.merge import merge
from hwangmod.farm.runner import render_job
from hwangmod.farm.shards import shard_from_env, shard_scenes
from hwangmod.farm.status import job_status
from hwangmod.render.raster_engine import RasterEngine
from hwangmod.validate import validate_dataset

SCENES = 5


def _job(tmp_path, name):
    return write_job(tmp_path, name, scenes=SCENES, views=2, width=96, height=72, extra='engine = "raster"\n')


def _files(root):
    """Every file of the dataset except the render book-keeping (timings differ by design)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("farm")
    job = _job(d, "ref")
    render_job(job, progress=False)
    files = _files(d / "out-ref")
    assert any(k.endswith("valid_poses_summary.json") for k in files)
    return d / "out-ref", files


def test_shards_partition_the_job():
    assert shard_scenes(7, (0, 3)) == [0, 3, 6] and shard_scenes(7, (2, 3)) == [2, 5]
    assert sorted(sum((shard_scenes(100, (i, 8)) for i in range(8)), [])) == list(range(100))
    assert shard_scenes(3, None) == [0, 1, 2]


def test_any_shard_layout_gives_the_same_bytes(reference, tmp_path):
    ref_root, ref = reference
    job = _job(tmp_path, "sh")
    for i in (2, 0, 1):  # any order, one shared output folder
        assert main(["render", str(job), "--shard", f"{i}/3", "--no-progress"]) == 0
    assert _files(tmp_path / "out-sh") == ref


@pytest.mark.slow  # subprocesses / a Dask cluster: 10-20 s
def test_kill_minus_9_then_resume_is_byte_identical(reference, tmp_path):
    ref_root, ref = reference
    job = _job(tmp_path, "kill")
    out = tmp_path / "out-kill"
    rng = random.Random(1234)
    moments = []
    for _attempt in range(6):
        p = subprocess.Popen([sys.executable, "-m", "hwangmod", "render", str(job), "--no-progress"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # wait until THIS run is inside a scene (its own progress marker names a scene and a stage other
        # than "done"; a temporary folder left by an earlier kill says nothing), then kill at a random moment
        marker = marker_path(out, "train_pbr", p.pid)
        t0 = time.time()
        while p.poll() is None and time.time() - t0 < 60:
            rec = read_marker(marker)
            if rec is not None and rec["stage"] != "done":
                break
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.1))
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
        p.wait()
        died = read_marker(marker)  # where the killed run was: a kill between scenes does not count
        if p.returncode == -signal.SIGKILL and died is not None and died["stage"] != "done":
            assert not (out / "train_pbr" / layout.scene_name(died["scene"])).is_dir() or died["stage"] == "write", died
            moments.append((died["scene"], died["stage"]))
        if len(moments) >= 3:
            break
    assert len(moments) >= 3, f"fewer than 3 kills landed inside a scene: {moments}"
    assert main(["render", str(job), "--no-progress"]) == 0
    assert not any(d.name.startswith(".tmp-") for d in (out / "train_pbr").iterdir())
    assert _files(out) == ref
    assert validate_dataset(out).findings == []
    st = job_status(job)
    assert st["scenes_done"] == SCENES and st["finalized"] and not st["failed"]


@pytest.mark.slow  # subprocesses / a Dask cluster: 10-20 s
def test_local_executor_two_workers(reference, tmp_path):
    ref_root, ref = reference
    job = _job(tmp_path, "loc")
    s = run_local(JobArgs(str(job)), workers=2, restart_every=1, progress=False)
    assert s.scenes_done == SCENES and s.scenes_failed == 0 and s.finalized
    assert _files(tmp_path / "out-loc") == ref
    logs = sorted(p.name for p in (tmp_path / "out-loc" / ".hwangmod" / "train_pbr" / "logs").iterdir())
    assert logs == ["shard-0-of-2.log", "shard-1-of-2.log"]


def test_workers_auto_plan_uses_every_core():
    from hwangmod.farm.executors import plan_workers

    for cores, want in ((1, (1, 1)), (2, (1, 2)), (4, (1, 4)), (8, (2, 4)), (16, (4, 4)), (64, (16, 4)), (6, (2, 3))):
        w, t = plan_workers(cores)
        assert (w, t) == want and w * t == cores  # never more threads than cores, none left idle
    assert plan_workers()[0] >= 1


def test_threads_override_reaches_every_shard_process(tmp_path):
    job = _job(tmp_path, "thr")
    a = JobArgs(str(job), threads=3)
    argv = a.argv((1, 4))
    assert argv[argv.index("--threads") + 1] == "3" and a.spec().render["threads"] == 3
    assert "--threads" not in JobArgs(str(job)).argv((0, 2))


@pytest.mark.slow  # subprocesses / a Dask cluster: 10-20 s
def test_local_executor_workers_auto_matches_reference(reference, tmp_path, capsys):
    ref_root, ref = reference
    job = _job(tmp_path, "auto")
    assert main(["render", str(job), "--no-progress", "--executor", "local", "--workers", "auto"]) == 0
    cap = capsys.readouterr()
    assert "--workers auto:" in cap.err and "peak memory" in cap.out
    assert _files(tmp_path / "out-auto") == ref


@pytest.mark.slow  # subprocesses / a Dask cluster: 10-20 s
def test_dask_local_cluster_two_workers(reference, tmp_path):
    ref_root, ref = reference
    distributed = pytest.importorskip("dask.distributed")
    job = _job(tmp_path, "dask")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        s = run_dask(JobArgs(str(job)), cluster.scheduler_address, shards=3, progress=False)
    assert s.scenes_done == SCENES and s.finalized
    assert _files(tmp_path / "out-dask") == ref


@pytest.mark.parametrize("env,count,want", [
    ({"SLURM_ARRAY_TASK_ID": "3", "SLURM_ARRAY_TASK_COUNT": "8"}, None, (3, 8)),
    ({"SLURM_ARRAY_TASK_ID": "4", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_COUNT": "8"}, None, (3, 8)),
    ({"JOB_COMPLETION_INDEX": "5"}, 16, (5, 16)),
    ({"AWS_BATCH_JOB_ARRAY_INDEX": "0"}, 2, (0, 2)),
])
def test_shard_from_environment(env, count, want):
    assert shard_from_env(env, count) == want


def test_shard_auto_from_env_in_cli(reference, tmp_path, monkeypatch):
    ref_root, ref = reference
    job = _job(tmp_path, "env")
    for i in range(2):
        monkeypatch.setenv("JOB_COMPLETION_INDEX", str(i))
        assert main(["render", str(job), "--shard", "auto", "--shard-count", "2", "--no-progress"]) == 0
    assert _files(tmp_path / "out-env") == ref


@pytest.mark.parametrize("argv,env,msg", [
    (["--shard", "3/2"], {}, "shard index 3 is outside 0..1"),
    (["--shard", "1/0"], {}, "shard count must be at least 1"),
    (["--shard=-1/4"], {}, "--shard must be I/N"),
    (["--shard", "two"], {}, "--shard must be I/N"),
    (["--shard", "auto"], {}, "none of SLURM_ARRAY_TASK_ID"),
    (["--shard", "auto"], {"JOB_COMPLETION_INDEX": "1"}, "pass --shard-count"),
    (["--shard", "auto"], {"SLURM_ARRAY_TASK_ID": "x", "SLURM_ARRAY_TASK_COUNT": "2"}, "is not an integer"),
    (["--shard", "auto", "--shard-count", "2"], {"AWS_BATCH_JOB_ARRAY_INDEX": "2"}, "outside 0..1"),
    (["--shard", "0/2", "--shard-count", "2"], {}, "--shard-count is only used with --shard auto"),
    (["--executor", "dask"], {}, "needs --scheduler"),
    (["--executor", "local", "--workers", "0"], {}, "--workers must be at least 1"),
    (["--executor", "local", "--workers", "many"], {}, "--workers must be a whole number or 'auto'"),
    (["--threads", "-1"], {}, "--threads must be 0 (all cores) or more"),
    (["--max-scenes", "0"], {}, "--max-scenes must be at least 1"),
])
def test_bad_shard_values_one_line_exit_2(tmp_path, capsys, monkeypatch, argv, env, msg):
    for k in ("SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX", "AWS_BATCH_JOB_ARRAY_INDEX"):
        monkeypatch.delenv(k, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    job = _job(tmp_path, "bad")
    rc = main(["render", str(job), "--no-progress", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out-bad" / "train_pbr").exists() or not any((tmp_path / "out-bad" / "train_pbr").iterdir())


class _Flaky(RasterEngine):
    """A renderer that crashes on one scene (by its index) and otherwise rasterises."""

    def __init__(self, fail_scene):
        super().__init__({})
        self.fail = fail_scene

    def build(self, spec, assets):
        if spec["scene_index"] == self.fail:
            raise RuntimeError("simulated Cycles crash")
        super().build(spec, assets)


def test_failed_scene_is_recorded_and_redone(reference, tmp_path, capsys):
    ref_root, ref = reference
    job = _job(tmp_path, "flaky")
    s = render_job(job, progress=False, renderer=_Flaky(2))
    assert s.scenes_failed == 1 and s.scenes_done == SCENES - 1 and not s.finalized
    st = job_status(job)
    assert st["scenes_done"] == SCENES - 1 and list(st["failed"]) == [2]
    assert "RuntimeError: simulated Cycles crash" in st["failed"][2]
    assert main(["jobs", "status", str(job)]) == 0
    out = capsys.readouterr().out
    assert f"{SCENES - 1}/{SCENES} scenes" in out and "failed scene 2: RuntimeError: simulated Cycles crash" in out
    s = render_job(job, progress=False)
    assert s.scenes_done == 1 and s.finalized and not job_status(job)["failed"]
    assert _files(tmp_path / "out-flaky") == ref


def test_merge_two_folders(tmp_path, capsys):
    a, b = _job(tmp_path, "a"), _job(tmp_path, "b")
    b.write_text(b.read_text().replace("seed = 7", "seed = 8").replace(f"scenes = {SCENES}", "scenes = 2"))
    render_job(a, progress=False)
    render_job(b, progress=False)
    src_a, src_b = tmp_path / "out-a", tmp_path / "out-b"
    out = tmp_path / "merged"
    assert main(["merge", str(out), str(src_a), str(src_b)]) == 0
    assert f"train_pbr {SCENES + 2} scenes" in capsys.readouterr().out
    assert validate_dataset(out).findings == []
    got = _files(out)
    # scene k of the merge is the k-th scene of the sources in order, every file byte for byte
    origin = [(src_a, k) for k in range(SCENES)] + [(src_b, k) for k in range(2)]
    for new, (src, sid) in enumerate(origin):
        mine = {k.split("/", 2)[2]: v for k, v in got.items() if k.startswith(f"train_pbr/{new:06d}/")}
        theirs = {k.split("/", 2)[2]: v for k, v in _files(src).items() if k.startswith(f"train_pbr/{sid:06d}/")}
        assert mine and mine == theirs, (new, src, sid)
    manifest = json.loads(got["merge_manifest.json"])
    assert manifest == {"train_pbr": {str(new): {"source": str(src.resolve()), "scene_id": sid}
                                      for new, (src, sid) in enumerate(origin)}}
    assert {k: v for k, v in got.items() if not k.startswith("train_pbr/") and k != "merge_manifest.json"} == {
        k: v for k, v in _files(src_a).items() if not k.startswith("train_pbr/")}  # camera and models as given
    summ = json.loads(got["train_pbr/valid_poses_summary.json"])
    ia = json.loads(_files(src_a)["train_pbr/valid_poses_summary.json"])
    ib = json.loads(_files(src_b)["train_pbr/valid_poses_summary.json"])
    for o in ("1", "2"):
        for key in ("num_images", "instances", "hidden_instances"):
            assert summ[o][key] == ia[o][key] + ib[o][key], (o, key)
        assert summ[o]["images"] == ia[o]["images"] + [[sid + SCENES, im] for sid, im in ib[o]["images"]]
    # --link: the merged scene files are the sources' files
    merge(tmp_path / "linked", [src_a, src_b], link=True)
    assert (tmp_path / "linked" / "train_pbr" / f"{SCENES:06d}" / "scene_gt.json").stat().st_ino == (
        src_b / "train_pbr" / "000000" / "scene_gt.json").stat().st_ino
    # refuses: a different camera, different models, a source that is no dataset, a non-empty output
    cam = src_b / "camera.json"
    good = cam.read_bytes()
    cam.write_bytes(good.replace(b"}", b', "extra": 1}', 1))
    assert main(["merge", str(tmp_path / "m2"), str(src_a), str(src_b)]) == 2
    err = capsys.readouterr().err
    assert "camera.json differs" in err and len(err.strip().splitlines()) == 1, err
    cam.write_bytes(good)
    (src_b / "models" / "obj_000001.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    assert main(["merge", str(tmp_path / "m2"), str(src_a), str(src_b)]) == 2
    err = capsys.readouterr().err
    assert "models/obj_000001.ply differs" in err and len(err.strip().splitlines()) == 1, err
    (tmp_path / "empty").mkdir()
    assert main(["merge", str(tmp_path / "m2"), str(src_a), str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "not a BOP dataset" in err and "empty" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m2").exists()  # nothing written by a refused merge
    assert main(["merge", str(out), str(src_a)]) == 2
    assert "not empty" in capsys.readouterr().err


def test_finalize_only(reference, tmp_path, capsys):
    job = _job(tmp_path, "fin")
    assert main(["render", str(job), "--no-progress", "--no-finalize"]) == 0
    assert not (tmp_path / "out-fin" / "camera.json").exists()
    capsys.readouterr()
    assert main(["render", str(job), "--finalize"]) == 0
    assert "finalized" in capsys.readouterr().out
    assert _files(tmp_path / "out-fin") == reference[1]
    os.environ.pop("JOB_COMPLETION_INDEX", None)
