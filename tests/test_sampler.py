"""The scene sampler alone (no bpy): determinism, no interpenetration, visible fruit, camera ranges."""

import ast
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import REPO, write_job
from hwangmod.core.errors import SpecError
from hwangmod.core.geometry import is_rotation
from hwangmod.core.raster import rasterize
from hwangmod.farm.job import load_job
from hwangmod.scene.assets import load_assets
from hwangmod.scene.presets import load_preset
from hwangmod.scene.sampler import sample_scene
from hwangmod.scene.spec import OCCLUDER_ID0, SamplingInputs, load_spec, posed_meshes, save_spec


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    job = load_job(write_job(tmp_path_factory.mktemp("s"), width=320, height=240))
    return job, load_assets(job.job["models"], job.job["occluders"], [1, 2])


def _scenes(job, assets, preset, n=4):
    job.preset = load_preset(REPO / "scenes" / f"{preset}.toml")
    return [sample_scene(job.preset, job.sampling(), assets, k) for k in range(n)]


def test_same_seed_same_scene_and_index_independence(setup, tmp_path):
    job, assets = setup
    a = _scenes(job, assets, "volume", 3)
    b = sample_scene(job.preset, job.sampling(), assets, 2)
    save_spec(tmp_path / "a.json", a[2])
    save_spec(tmp_path / "b.json", b)
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    save_spec(tmp_path / "c.json", a[1])
    assert (tmp_path / "a.json").read_bytes() != (tmp_path / "c.json").read_bytes()
    back = load_spec(tmp_path / "a.json")
    np.testing.assert_allclose(back["fruits"][0]["R"], a[2]["fruits"][0]["R"])
    job.job["seed"] += 1
    c = sample_scene(job.preset, job.sampling(), assets, 2)
    job.job["seed"] -= 1
    assert not np.allclose(c["fruits"][0]["t"], b["fruits"][0]["t"])


@pytest.mark.parametrize("preset", ["volume", pytest.param("canopy", marks=pytest.mark.slow), "single"])
def test_no_interpenetration_checked_by_ray_containment(setup, preset):
    """Independent check: trimesh's ray-based point containment of surface samples of every other fruit."""
    job, assets = setup
    for scene in _scenes(job, assets, preset, 2):
        posed = []
        for f in scene["fruits"]:
            m = assets.models[f["obj_id"]].mesh
            tm = trimesh.Trimesh(m.vertices @ f["R"].T + f["t"], m.faces, process=False)
            posed.append(tm)
            assert is_rotation(f["R"])
        for i, a in enumerate(posed):
            pts = a.sample(1500, seed=i)
            for j, b in enumerate(posed):
                if i != j and np.linalg.norm(a.centroid - b.centroid) < 150:
                    assert not b.contains(pts).any(), f"fruit {i} penetrates fruit {j}"
        if preset == "canopy":
            assert all(abs(f["R"][2, 2]) > np.cos(np.radians(31)) for f in scene["fruits"])  # stem up


@pytest.mark.parametrize("preset", ["volume", pytest.param("canopy", marks=pytest.mark.slow), "single"])
def test_every_view_sees_a_fruit_and_distances_in_range(setup, preset):
    job, assets = setup
    K, W, H = job.K(), job.render["width"], job.render["height"]
    lo, hi = load_preset(REPO / "scenes" / f"{preset}.toml")["camera"]["distance_mm"]
    near_far = []
    for scene in _scenes(job, assets, preset, 3):
        assert len(scene["views"]) == 2
        for v in scene["views"]:
            meshes, ids = posed_meshes(scene["fruits"], scene["occluders"], assets, v["R_w2c"], v["t_w2c"])
            _, idx = rasterize(K, W, H, meshes, ids)
            fruit_px = np.bincount(idx[(idx > 0) & (idx < OCCLUDER_ID0)].ravel())
            assert fruit_px.max() >= 10
            z = [(v["R_w2c"] @ f["t"] + v["t_w2c"])[2] for f in scene["fruits"]]
            near_far.append(min(d for d in z if d > 0))
            eye = -v["R_w2c"].T @ v["t_w2c"]
            assert min(np.linalg.norm(f["t"] - eye) for f in scene["fruits"]) < hi + 400
    if preset != "single":
        assert min(near_far) < 300 < max(near_far)  # both harvest and navigation ranges occur


@pytest.mark.slow
def test_leaves_present_and_some_between(setup):
    job, assets = setup
    scenes = _scenes(job, assets, "canopy", 2)
    assert all(sum(o["kind"] == "leaf" for o in s["occluders"]) >= 20 for s in scenes)
    assert all(any(o["kind"] == "branch" for o in s["occluders"]) for s in scenes)


def test_sampling_inputs_come_from_the_job_file(tmp_path):
    """JobSpec.sampling() carries the job file's numbers (written here by hand), and nothing else is needed."""
    job = load_job(write_job(tmp_path, views=3, width=200, height=100,
                             extra="[camera]\nfx = 250.0\ncx = 90.5\n[sequence]\nenabled = true\nstart_mm = 700.0"))
    s = job.sampling()
    assert (s.seed, s.views, s.width, s.height) == (7, 3, 200, 100)
    np.testing.assert_array_equal(s.K, [[250.0, 0, 90.5], [0, 250.0, 49.5], [0, 0, 1]])  # fy = fx, cy = (H - 1) / 2
    assert s.sequence["start_mm"] == 700.0 and s.sequence["trajectory"] == "approach"
    assert load_job(write_job(tmp_path, name="plain")).sampling().sequence is None


def test_sampler_needs_only_sampling_inputs(setup):
    """A hand-made SamplingInputs (no JobSpec) gives the same scene; a sequence gets frames on one line."""
    job, assets = setup
    preset = load_preset(REPO / "scenes" / "volume.toml")
    K = np.array([[307.5, 0, 159.5], [0, 307.5, 119.5], [0, 0, 1]])
    mine = SamplingInputs(seed=7, views=2, width=320, height=240, K=K)
    a, b = sample_scene(preset, mine, assets, 1), sample_scene(preset, job.sampling(), assets, 1)
    assert a["image"]["width"] == 320 and np.array_equal(a["image"]["K"], K) and "sequence" not in a
    assert all(np.array_equal(x["t"], y["t"]) for x, y in zip(a["fruits"], b["fruits"]))
    seq = {"trajectory": "approach", "start_mm": 800.0, "end_mm": 200.0, "length_mm": 600.0, "elevation_deg": 10.0}
    s = sample_scene(preset, SamplingInputs(7, 5, 320, 240, K, seq), assets, 1)
    assert s["sequence"] == {"trajectory": "approach", "frames": 5} and len(s["views"]) == 5
    eyes = np.array([-v["R_w2c"].T @ v["t_w2c"] for v in s["views"]])
    centre = np.mean([f["t"] for f in s["fruits"]], axis=0)
    dist = np.linalg.norm(eyes - centre, axis=1)
    np.testing.assert_allclose(dist, np.linspace(800.0, 200.0, 5), atol=1e-6)  # straight approach, evenly spaced
    np.testing.assert_allclose(np.linalg.matrix_rank(eyes[1:] - eyes[0], tol=1e-6), 1)


def test_index_ids_in_posed_meshes(setup):
    job, assets = setup
    scene = _scenes(job, assets, "volume", 1)[0]
    v = scene["views"][0]
    _, ids = posed_meshes(scene["fruits"], scene["occluders"], assets, v["R_w2c"], v["t_w2c"])
    n, m = len(scene["fruits"]), len(scene["occluders"])
    assert ids == list(range(1, n + 1)) + list(range(1000, 1000 + m))


def test_missing_models_is_a_spec_error_on_job_models(tmp_path):
    models = tmp_path / "models"
    shutil.copytree(REPO / "meshes" / "models", models)
    info = next(p for p in models.iterdir() if p.suffix == ".json")
    info.unlink()
    with pytest.raises(SpecError, match=r"job\.models.*is missing"):
        load_assets(models, REPO / "meshes" / "occluders", [1, 2], spec_path="job.toml")
    shutil.copy(REPO / "meshes" / "models" / info.name, info)
    (models / "obj_000002.ply").unlink()
    with pytest.raises(SpecError, match=r"job\.models.*obj_000002\.ply is missing"):
        load_assets(models, REPO / "meshes" / "occluders", [1, 2], spec_path="job.toml")
    with pytest.raises(SpecError, match=r"obj_id 5 is not in"):
        load_assets(models, REPO / "meshes" / "occluders", [1, 5], spec_path="job.toml")


def test_renderers_import_the_spec_not_the_sampler():
    for name in ("blender.py", "raster_engine.py"):
        tree = ast.parse((Path(REPO) / "hwangmod" / "render" / name).read_text())
        mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert "hwangmod.scene.spec" in mods and "hwangmod.scene.sampler" not in mods, name


def test_hull_test_culls_agree_with_the_full_product(setup):
    """inside_hull's inscribed-sphere and spread-facet culls change no answer: against the plain N x F
    product and (margin 0) scipy's Delaunay point location, on points in a shell around a fruit's hull."""
    from scipy.spatial import Delaunay

    from hwangmod.scene.assets import any_inside_hull, inside_hull

    shape = setup[1].models[1]
    eq, v = shape.hull_eq, shape.mesh.vertices
    rng = np.random.default_rng(3)
    d = rng.normal(size=(6000, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.5, 1.1, (6000, 1)) * shape.radius
    for margin in (0.0, 0.5, 3.0):
        ref = (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1) <= margin
        assert 0 < ref.sum() < len(pts)
        assert np.array_equal(inside_hull(eq, pts, margin), ref), margin
        outside = pts[~ref]
        assert not any_inside_hull(eq, outside, margin) and any_inside_hull(eq, outside[:50].tolist() + [[0, 0, 0]], margin)
    assert np.array_equal(inside_hull(eq, pts), Delaunay(v).find_simplex(pts) >= 0)
