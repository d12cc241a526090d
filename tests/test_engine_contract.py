"""The engine contract (scene/spec.py ``Engine``, ``Passes``; render ``create_engine``), the job-TOML
builder, and ``hwangmod merge`` of shard folders that were never finalised (issue 26 items 2-3, issue 30
item 1). Raster engine unless marked: no bpy needed."""

import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, needs_bpy, write_job
from hwangmod.cli import main
from hwangmod.farm.job import job_toml, load_job
from hwangmod.farm.runner import render_job
from hwangmod.render import create_engine
from hwangmod.render.raster_engine import RasterEngine
from hwangmod.scene.index_pass import SKY_ID
from hwangmod.scene.spec import Engine, Passes
from hwangmod.validate import validate_dataset

RASTER = 'engine = "raster"\n'


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(Path(root).rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts}


# ---------------------------------------------------------------- job_toml
def test_job_toml_is_read_back_as_written(tmp_path):
    odd = tmp_path / 'a "quoted" \\ dir'
    text = job_toml(job={"name": "t", "scenes": 3, "seed": 11, "scene": REPO / "scenes/volume.toml", "output": odd,
                         "models": REPO / "meshes/models", "occluders": REPO / "meshes/occluders"},
                    render={"engine": "raster", "width": 80, "height": 60, "adaptive_threshold": 0.0,
                            "threads": None},
                    sequence={"enabled": True, "start_mm": 500.0}, effects={"noise": True, "wb_gain": [0.9, 1.1]})
    raw = tomllib.loads(text)  # an independent TOML reader
    assert raw["job"]["output"] == str(odd) and "threads" not in raw["render"]
    assert raw["effects"]["wb_gain"] == [0.9, 1.1] and raw["sequence"]["enabled"] is True
    (tmp_path / "j.toml").write_text(text)
    spec = load_job(tmp_path / "j.toml")
    assert spec.job["scenes"] == 3 and spec.job["seed"] == 11 and spec.job["output"] == str(odd.resolve())
    assert spec.render["width"] == 80 and spec.sequence["start_mm"] == 500.0 and spec.effects["noise"] is True
    with pytest.raises(ValueError, match="unknown key 'widht' in \\[render\\]"):
        job_toml(render={"widht": 3})
    with pytest.raises(ValueError, match="unknown job section \\[rendr\\]"):
        job_toml(rendr={})


# ---------------------------------------------------------------- the engine contract
def test_create_engine_is_lazy_and_checks_the_name():
    code = ("import sys; from hwangmod.render import create_engine; from hwangmod.scene.spec import Engine; "
            "e = create_engine({'engine': 'raster'}); print(isinstance(e, Engine), 'bpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO).stdout
    assert out.split() == ["True", "False"]
    with pytest.raises(ValueError, match="unknown render engine 'eevee'"):
        create_engine({"engine": "eevee"})


def _check_passes(p, W, H):
    assert set(Passes.__required_keys__) == {"rgb", "rgb_linear", "depth_mm", "index"} <= set(p), sorted(p)
    assert p["rgb"].shape == (H, W, 3) and p["rgb"].dtype == np.uint8
    assert p["rgb_linear"].shape == (H, W, 3) and p["rgb_linear"].dtype == np.float32
    assert p["depth_mm"].shape == (H, W) and p["depth_mm"].dtype == np.float64
    assert p["index"].shape == (H, W) and p["index"].dtype == np.int32
    # depth and index describe the same surfaces: a pixel has a depth exactly where it sees something
    assert np.array_equal(p["depth_mm"] > 0, p["index"] != SKY_ID)
    assert (p["index"] != SKY_ID).any()


def test_raster_engine_keeps_the_contract(tmp_path):
    spec = load_job(write_job(tmp_path, "c", scenes=1, views=1, width=64, height=48, extra=RASTER))
    from hwangmod.scene.sampler import sample_scene

    assets = spec.assets()
    scene = sample_scene(spec.preset, spec.sampling(), assets, 0)
    e = create_engine(spec.render)
    assert isinstance(e, RasterEngine) and isinstance(e, Engine)
    e.build(scene, assets)
    _check_passes(e.render_view(scene["views"][0]), 64, 48)
    assert e.device == "" and e.label_seconds == 0.0
    e.close()


@needs_bpy
def test_cycles_engine_keeps_the_contract(tmp_path):
    spec = load_job(write_job(tmp_path, "cy", scenes=1, views=1, width=32, height=24, samples=1,
                              extra="threads = 1\n"))
    from hwangmod.scene.sampler import sample_scene

    assets = spec.assets()
    scene = sample_scene(spec.preset, spec.sampling(), assets, 0)
    e = create_engine(spec.render)
    assert isinstance(e, Engine) and type(e).__name__ == "BlenderRenderer"
    e.build(scene, assets)
    p = e.render_view(scene["views"][0])
    _check_passes(p, 32, 24)
    assert e.device == "CPU" or e.device.split()[0] in ("OPTIX", "CUDA")
    assert e.label_seconds > 0  # the default 1.5 px RGB filter needs the separate label render
    tmp = Path(e._tmp.name)
    assert tmp.is_dir()
    e.close()
    assert not tmp.exists()


class _Reporting(RasterEngine):
    """A raster engine that reports a device and 0.25 s of label render per view, as Cycles would."""

    device = "TEST-DEVICE"

    def __init__(self, cfg):
        super().__init__(cfg)
        self.label_seconds, self.closed = 0.0, False

    def render_view(self, view):
        self.label_seconds += 0.25
        return super().render_view(view)

    def close(self):
        self.closed = True


def test_runner_books_what_the_engine_reports(tmp_path):
    spec = load_job(write_job(tmp_path, "rep", scenes=2, views=2, width=48, height=36, extra=RASTER))
    eng = _Reporting(spec.render)
    done = []
    s = render_job(spec, progress=False, renderer=eng, on_scene_done=lambda k, summ: done.append((k, summ.images)))
    assert s.device == "TEST-DEVICE" and f"on {eng.device}" in s.line()
    assert s.stages["label pass"] == pytest.approx(0.25 * 4)  # the label seconds the engine reported
    assert not eng.closed  # the caller's engine: the caller closes it
    assert done == [(0, 2), (1, 4)]
    for st in ("sample", "build", "annotate", "write"):
        assert s.stages[st] > 0 and s.stages_cpu[st] >= 0, st


# ---------------------------------------------------------------- merge of un-finalised shards
@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    """A 4-scene raster job rendered whole, and as shards 0/2 and 1/2 into their own folders (the CLI)."""
    d = tmp_path_factory.mktemp("shards")
    job = write_job(d, "sh", scenes=4, views=2, width=64, height=48, extra=RASTER)
    assert main(["render", str(job), "--no-progress", "--out", str(d / "whole")]) == 0
    for i, part in enumerate(("part-a", "part-b")):
        assert main(["render", str(job), "--no-progress", "--shard", f"{i}/2", "--out", str(d / part)]) == 0
    return d, job


def test_merge_of_unfinalised_shards_is_the_whole_render(shards, capsys):
    d, _ = shards
    assert not (d / "part-a" / "camera.json").exists()  # a shard in its own folder is never finalised
    capsys.readouterr()
    assert main(["merge", str(d / "all"), str(d / "part-a"), str(d / "part-b")]) == 0
    assert "scene ids kept" in capsys.readouterr().out
    got = _files(d / "all")
    manifest = json.loads(got.pop("merge_manifest.json"))
    assert got == _files(d / "whole")  # every file byte for byte: the dataset one process renders
    assert manifest["train_pbr"]["2"] == {"source": str((d / "part-a").resolve()), "scene_id": 2}
    assert validate_dataset(d / "all").errors == 0
    # a finalised dataset and a shard folder mix: the finalised one's shared files are compared
    assert main(["merge", str(d / "mixed"), str(d / "whole"), str(d / "part-b")]) == 0
    assert len(layout_scene_ids(d / "mixed")) == 6 and validate_dataset(d / "mixed").errors == 0


def layout_scene_ids(root):
    from hwangmod.bop.layout import DatasetLayout

    return DatasetLayout(root).scene_ids("train_pbr")


def test_merge_says_what_to_run_when_a_shard_cannot_be_finalised(shards, tmp_path, capsys):
    d, job = shards
    bare = tmp_path / "bare"
    shutil.copytree(d / "part-a", bare, ignore=shutil.ignore_patterns(".hwangmod"))
    capsys.readouterr()
    assert main(["merge", str(tmp_path / "m"), str(bare), str(d / "part-b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a BOP dataset" in err[0] and f"hwangmod render JOB --out {bare} --finalize" in err[0]
    assert not (tmp_path / "m").exists()
    # the models folder that the render used is gone: the line names it and the job
    models = tmp_path / "models"
    shutil.copytree(REPO / "meshes" / "models", models)
    j2 = tmp_path / "j2.toml"
    j2.write_text(job.read_text().replace(str(REPO / "meshes" / "models"), str(models))
                  .replace(str(d / "out-sh"), str(tmp_path / "p")))
    assert main(["render", str(j2), "--no-progress", "--shard", "0/2"]) == 0
    shutil.rmtree(models)
    capsys.readouterr()
    assert main(["merge", str(tmp_path / "m"), str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(models) in err[0] and f"hwangmod render {j2} --out" in err[0], err
