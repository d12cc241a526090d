"""Orchard sequences (hwangmod.scene.layouts.orchard_paths): tiny raster-engine jobs along the alley and
approaching a ripe fruit render and validate, every fruit keeps one track id and one world pose across the
frames, the approach ends ``end_mm`` from a ripe fruit and the alley drive's speed (camera centres x the
frame rate) lies in the preset's range; ``track --from-gt`` and ``eval tracking`` run on them."""

import json

import numpy as np
import pytest

from conftest import REPO, write_job
from hwangmod.bop.dataset import load_classes
from hwangmod.cli import main
from hwangmod.farm.runner import render_job
from hwangmod.validate import validate_dataset

FPS = 10.0
SPEED = [250.0, 450.0]  # mm/s
DRIVE = 3  # approach job: alley frames before the approach
START, END = 1200.0, 200.0
FRAMES = 9


def _job(d, name, trajectory):
    """A 1-scene 128x96 raster job of the young orchard preset with a few [orchard] pace keys, [sequence] on."""
    d.mkdir(parents=True, exist_ok=True)
    preset = (REPO / "scenes" / "orchard_young.toml").read_text().replace(
        "[orchard]\n", f"[orchard]\nframe_rate_hz = {FPS}\nalley_speed_mm_s = {SPEED}\ndrive_frames = {DRIVE}\n")
    (d / "orchard_seq.toml").write_text(preset)
    job = write_job(d, name, scenes=1, views=FRAMES, width=128, height=96, scene="orchard_young",
                    extra=f'engine = "raster"\n[sequence]\nenabled = true\ntrajectory = "{trajectory}"\n'
                          f"start_mm = {START}\nend_mm = {END}\nelevation_deg = 5.0\n")
    job.write_text(job.read_text().replace(str(REPO / "scenes" / "orchard_young.toml"), str(d / "orchard_seq.toml")))
    render_job(job, progress=False)
    return d / f"out-{name}"


@pytest.fixture(scope="module")
def approach(tmp_path_factory):
    return _job(tmp_path_factory.mktemp("orchard_seq"), "approach", "approach")


@pytest.fixture(scope="module")
def alley(tmp_path_factory):
    return _job(tmp_path_factory.mktemp("orchard_seq"), "row", "row")


def _scene(ds):
    sd = ds / "train_pbr" / "000000"
    return [json.loads((sd / f).read_text()) for f in ("scene_gt.json", "scene_camera.json", "scene_tracks.json",
                                                        "scene_gt_info.json")]


def _centres(cams):
    """Camera centres (mm, world) of the frames in im_id order: c = -R_w2c^T t_w2c."""
    out = []
    for k in sorted(cams, key=int):
        R = np.array(cams[k]["cam_R_w2c"], float).reshape(3, 3)
        out.append(-R.T @ np.array(cams[k]["cam_t_w2c"], float))
    return np.array(out)


def _world_fruit(gt, cams):
    """{gt_id: (frames, 3)} fruit centres in the world, from each frame's model -> camera pose."""
    out: dict = {}
    for k in sorted(gt, key=int):
        R = np.array(cams[k]["cam_R_w2c"], float).reshape(3, 3)
        t = np.array(cams[k]["cam_t_w2c"], float)
        for g, a in enumerate(gt[k]):
            out.setdefault(g, []).append(R.T @ (np.array(a["cam_t_m2c"], float) - t))
    return {g: np.array(v) for g, v in out.items()}


@pytest.mark.parametrize("which", ["approach", "alley"])
def test_sequence_validates_and_every_fruit_keeps_one_track(which, request):
    ds = request.getfixturevalue(which)
    gt, cams, tracks, _ = _scene(ds)
    assert validate_dataset(ds).findings == []
    assert tracks["frames"] == list(range(FRAMES)) and len(cams) == FRAMES
    assert tracks["trajectory"] == ("approach" if which == "approach" else "row")
    n = len(gt["0"])
    assert n >= 1 and all(len(gt[k]) == n for k in gt)
    assert sorted(tracks["tracks"], key=int) == [str(g) for g in range(n)]
    assert len(set(tracks["tracks"].values())) == n  # one track id per fruit, none shared
    for k in gt:
        assert [a["obj_id"] for a in gt[k]] == [tracks["obj_ids"][str(g)] for g in range(n)]
    for g, w in _world_fruit(gt, cams).items():  # a static world: each fruit at one place in every frame
        assert np.abs(w - w[0]).max() < 1e-2, g


def test_approach_ends_at_end_mm_from_a_ripe_fruit(approach):
    gt, cams, _, info = _scene(approach)
    c = _centres(cams)
    ripe = set(load_classes(approach).obj_ids_of("ripe"))
    world = _world_fruit(gt, cams)
    ripe_g = [g for g in world if gt["0"][g]["obj_id"] in ripe]
    target = min(ripe_g, key=lambda g: np.linalg.norm(world[g][0] - c[-1]))
    d = np.linalg.norm(world[target][0] - c, axis=1)
    assert d[-1] == pytest.approx(END, abs=0.5) and d[DRIVE] == pytest.approx(START, abs=0.5)
    assert np.all(np.diff(d[DRIVE:]) < 0)  # straight towards it
    # the last frame looks at the fruit: its centre projects to the image centre, and it shows
    last = str(FRAMES - 1)
    t = np.array(gt[last][target]["cam_t_m2c"], float)
    assert np.hypot(t[0], t[1]) < 1e-3 * t[2] and info[last][target]["visib_fract"] > 0
    # the drive before the approach: along +X at the alley speed, up to the approach's first centre
    step = np.diff(c[: DRIVE + 1], axis=0)
    assert np.allclose(step[:, 1:], 0, atol=1e-6) and np.all(step[:, 0] > 0)
    assert np.all((SPEED[0] - 1e-6 <= step[:, 0] * FPS) & (step[:, 0] * FPS <= SPEED[1] + 1e-6))


def test_alley_speed_and_distance_to_the_row(alley):
    gt, cams, _, _ = _scene(alley)
    c = _centres(cams)
    v = np.linalg.norm(np.diff(c, axis=0), axis=1) * FPS  # mm/s
    assert np.all((SPEED[0] - 1e-6 <= v) & (v <= SPEED[1] + 1e-6)) and np.ptp(v) < 1e-6
    assert np.allclose(np.diff(c[:, 1:], axis=0), 0, atol=1e-6)  # along the row (world X), level
    world = _world_fruit(gt, cams)
    gap = min(w[0][1] for w in world.values()) - c[0, 1]  # camera to the nearest fruit, across the alley
    assert gap > START - 100.0  # every fruit behind the row's face (fruit radius < 50 mm beyond a leaf)


def test_track_from_gt_and_tracking_eval_on_an_orchard_approach(approach, tmp_path, capsys):
    out = tmp_path / "tracks"
    assert main(["track", str(approach), "--split", "train_pbr", "--from-gt", "--out", str(out)]) == 0
    assert f"tracked 1 sequences, {FRAMES} frames" in capsys.readouterr().out
    modes = json.loads((out / "train_pbr" / "000000_modes.json").read_text())
    assert [m["im_id"] for m in modes] == list(range(FRAMES))
    # 9 frames over a 1 m approach: steps of 200 mm, too coarse for SORT's IoU gate near the fruit (the
    # last frames start new, not yet confirmed tracks), so only the first frames are held to the GT here
    assert modes[0]["mode"] == "navigation" and modes[0]["tracks"]
    assert main(["eval", "tracking", str(out), "--dataset", str(approach), "--split", "train_pbr", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["overall"]
    assert rep["num_false_positives"] == 0 and 0 < rep["idf1"] <= 1  # exact GT boxes: no false track


def test_an_approach_without_ripe_fruit_is_one_clear_error(tmp_path):
    from hwangmod.core.errors import HwangmodError
    from hwangmod.farm.job import load_job
    from hwangmod.scene.assets import load_assets
    from hwangmod.scene.presets import load_preset
    from hwangmod.scene.sampler import sample_scene

    preset = (REPO / "scenes" / "orchard_young.toml").read_text().replace(
        'classes = ["ripe", "unripe"]\nclass_weights = [0.6, 0.4]', 'classes = ["unripe"]\nclass_weights = [1.0]')
    (tmp_path / "green.toml").write_text(preset)
    job = load_job(write_job(tmp_path, "g", views=4, extra='[sequence]\nenabled = true\ntrajectory = "approach"\n'))
    j = job.job
    assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
    with pytest.raises(HwangmodError, match="no ripe fruit on the tree to approach"):
        sample_scene(load_preset(tmp_path / "green.toml"), job.sampling(), assets, 0)
