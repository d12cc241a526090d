"""Real-image path: calibration on synthetic checkerboard photos of known intrinsics and distortion,
solvePnP poses, annotated images that validate clean, exact and deterministic mixing and splitting."""

import json

import cv2
import numpy as np
import pytest

from conftest import REPO, write_job
from hwangmod.annotate.calibrate import board_points, calibrate
from hwangmod.annotate.label import add_image, dump_points
from hwangmod.annotate.masks import annotate_image, label_poses
from hwangmod.annotate.pnp import solve_pose
from hwangmod.bop import images, jsonio
from hwangmod.bop.dataset import load_models, load_scene
from hwangmod.bop.layout import DatasetLayout
from hwangmod.bop.ply import read_ply_strict, vertex_normals
from hwangmod.cli import main
from hwangmod.compose import mix, split_dataset
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import look_at, rotation_angle_deg
from hwangmod.farm.runner import render_job
from hwangmod.validate import validate_dataset

K_TRUE = np.array([[600.0, 0, 322.0], [0, 605.0, 238.0], [0, 0, 1]])
DIST_TRUE = np.array([-0.12, 0.05, 0.001, -0.0005, 0.0])
COLS, ROWS, SQ = 9, 6, 25.0


def _board_photo(R, t, rng, W=640, H=480):
    """Ray-trace a printed checkerboard through a distorted pinhole camera (exact geometry)."""
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pix = np.stack([uu.ravel(), vv.ravel()], 1).reshape(-1, 1, 2)
    d = cv2.undistortPoints(pix, K_TRUE, DIST_TRUE).reshape(-1, 2)
    d = np.hstack([d, np.ones((len(d), 1))])
    n = R[:, 2]
    s = (n @ t) / (d @ n)
    Xb = (s[:, None] * d - t) @ R  # board frame
    i, j = np.floor(Xb[:, 0] / SQ + 1), np.floor(Xb[:, 1] / SQ + 1)
    inside = (i >= 0) & (i <= COLS) & (j >= 0) & (j <= ROWS)
    im = np.where(inside & ((i + j) % 2 == 0), 30.0, 225.0).reshape(H, W)
    im = cv2.GaussianBlur(im, (0, 0), 0.8) + rng.normal(0, 2.0, im.shape)
    return np.clip(im, 0, 255).astype(np.uint8)


@pytest.mark.slow
def test_calibration_recovers_intrinsics(tmp_path, capsys):
    rng = np.random.default_rng(0)
    centre = np.array([COLS * SQ / 2, ROWS * SQ / 2, 0.0])
    paths = []
    for k in range(10):
        eye = centre + np.array([rng.uniform(-150, 150), rng.uniform(-120, 120), -rng.uniform(380, 520)])
        R, t = look_at(eye, centre + rng.normal(0, 15, 3), up=(0, -1, 0), roll_rad=rng.uniform(-0.3, 0.3))
        p = tmp_path / f"board_{k:02d}.png"
        cv2.imwrite(str(p), _board_photo(R, t, rng))
        paths.append(p)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    out = tmp_path / "cam" / "camera.json"
    out.parent.mkdir()
    assert main(["calibrate", *map(str, paths), str(blank), "--board", "9x6", "--square", "25", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "rejected" in text and "blank.png: no 9x6 checkerboard found" in text
    cam = jsonio.load_camera(out)
    for got, want in ((cam["K"][0, 0], 600.0), (cam["K"][1, 1], 605.0), (cam["K"][0, 2], 322.0), (cam["K"][1, 2], 238.0)):
        assert abs(got - want) / want < 0.01, (got, want)
    side = json.loads((tmp_path / "cam" / "camera_calibration.json").read_text())
    assert side["rms_px"] < 0.5 and abs(side["dist"][0] - DIST_TRUE[0]) < 0.03 and len(side["images"]) == 10
    with pytest.raises(HwangmodError, match="COLSxROWS"):
        calibrate(paths, "9", 25.0)
    assert board_points(3, 2, 10.0).tolist()[-1] == [20.0, 10.0, 0.0]


def _model():
    return read_ply_strict(REPO / "meshes" / "models" / "obj_000001.ply")


def test_solvepnp_recovers_pose_and_refuses_degenerate_input():
    m = _model()
    rng = np.random.default_rng(1)
    R, t = look_at(np.array([80.0, -60, -450]), np.zeros(3), up=(0, -1, 0))
    n = vertex_normals(m.vertices, m.faces)
    Pc = m.vertices @ R.T + t
    front = np.flatnonzero(np.einsum("ij,ij->i", n @ R.T, Pc) < 0)
    idx = rng.choice(front, 20, replace=False)
    uv = (Pc[idx] @ K_TRUE.T)
    uv = uv[:, :2] / uv[:, 2:3] + rng.normal(0, 0.5, (20, 2))
    for method in ("sqpnp", "ransac"):
        res = solve_pose(m.vertices[idx], uv, K_TRUE, method)
        assert np.linalg.norm(res.t - t) < 10.0 and rotation_angle_deg(res.R @ R.T) < 5.0
        assert res.rms_px < 1.5
    with pytest.raises(HwangmodError, match="at least 4"):
        solve_pose(m.vertices[idx[:3]], uv[:3], K_TRUE)
    line = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0.0], [40, 0, 0]])
    with pytest.raises(HwangmodError, match="model points are collinear"):
        solve_pose(line, uv[:5], K_TRUE)
    # a pair whose model point lies behind the camera (its pixel mirrored): no pose in front explains it
    P = rng.uniform(-30, 30, (10, 3))
    P[-1] = [0, 0, -400.0]
    Pc = P + [0, 0, 300.0]
    mirrored = Pc[:, :2] / np.abs(Pc[:, 2:3]) * 600 + [320, 240]
    with pytest.raises(HwangmodError, match="behind the camera"):
        solve_pose(P, mirrored, np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]))
    with pytest.raises(HwangmodError, match="image points are collinear"):
        solve_pose(m.vertices[idx[:5]], np.array([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0]]) * 10 + 100, K_TRUE)


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("real")
    a = write_job(d, "a", scenes=4, views=2, width=128, height=96, extra='engine = "raster"\n')
    b = write_job(d, "b", scenes=3, views=2, width=128, height=96, extra='engine = "raster"\n')
    b.write_text(b.read_text().replace("seed = 7", "seed = 9"))
    render_job(a, progress=False)
    render_job(b, progress=False)
    return d / "out-a", d / "out-b"


@pytest.mark.slow
def test_annotated_image_validates_and_matches_the_poses(sources, tmp_path, capsys):
    src = sources[0]
    sl = src / "train_pbr" / "000000"
    gt = jsonio.load_scene_gt(sl / "scene_gt.json")[0]
    info = jsonio.load_scene_gt_info(sl / "scene_gt_info.json")[0]
    K = jsonio.load_scene_camera(sl / "scene_camera.json")[0]["cam_K"]
    rng = np.random.default_rng(2)
    inst = []
    for g, i in zip(gt, info):
        if i["visib_fract"] < 0.3:
            continue
        m = read_ply_strict(REPO / "meshes" / "models" / f"obj_{g['obj_id']:06d}.ply")
        Pc = m.vertices @ g["cam_R_m2c"].T + g["cam_t_m2c"]
        n = vertex_normals(m.vertices, m.faces) @ g["cam_R_m2c"].T
        idx = rng.choice(np.flatnonzero(np.einsum("ij,ij->i", n, Pc) < 0), 12, replace=False)
        uv = Pc[idx] @ K.T
        inst.append((g["obj_id"], m.vertices[idx], uv[:, :2] / uv[:, 2:3]))
    assert len(inst) >= 1
    pts = tmp_path / "points.json"
    dump_points(pts, inst)
    out = tmp_path / "realds"
    assert main(["annotate", "add", str(out), "--split", "train_real", "--image", str(sl / "rgb" / "000000.jpg"),
                 "--camera", str(src / "camera.json"), "--points", str(pts), "--models", str(REPO / "meshes" / "models")]) == 0
    text = capsys.readouterr().out
    assert "reprojection RMS" in text and "added train_real/000000 image 0" in text
    r2 = add_image(out, "train_real", sl / "rgb" / "000001.jpg", src / "camera.json", pts)  # a second image (same points)
    assert r2["im_id"] == 1
    rep = validate_dataset(out)
    assert rep.errors == 0, [f.line() for f in rep.findings]
    got = jsonio.load_scene_gt(out / "train_real" / "000000" / "scene_gt.json")[0]
    for (o, _, _), g in zip(inst, got):
        ref = next(x for x in gt if x["obj_id"] == o and np.linalg.norm(x["cam_t_m2c"] - g["cam_t_m2c"]) < 5)
        assert rotation_angle_deg(ref["cam_R_m2c"] @ g["cam_R_m2c"].T) < 1.0
    assert main(["annotate", "check", str(out), "--split", "train_real", "--out", str(tmp_path / "ov")]) == 0
    assert (tmp_path / "ov" / "000000_000000.png").exists()
    bad = tmp_path / "bad.json"
    dump_points(bad, [(inst[0][0], inst[0][1][:3], inst[0][2][:3])])
    assert main(["annotate", "add", str(out), "--image", str(sl / "rgb" / "000000.jpg"), "--camera",
                 str(src / "camera.json"), "--points", str(bad)]) == 2
    assert "at least 4 point pairs" in capsys.readouterr().err


@pytest.mark.slow
def test_mix_is_exact_and_deterministic(sources, tmp_path, capsys):
    a, b = sources
    args = ["mix", str(tmp_path / "m1"), "--source", f"{a}:train_pbr:7", "--source", f"{b}:train_pbr:3", "--total", "10"]
    assert main(args) == 0
    assert "mixed 10 images (7 + 3)" in capsys.readouterr().out
    man = json.loads((tmp_path / "m1" / "train" / "mix_manifest.json").read_text())["0"]
    srcs = [v["source"] for v in man.values()]
    assert srcs.count(str(a.resolve())) == 7 and srcs.count(str(b.resolve())) == 3
    assert len({(v["source"], v["scene_id"], v["im_id"]) for v in man.values()}) == 10  # no repeats
    r = mix(tmp_path / "m2", [f"{a}:train_pbr:7", f"{b}:train_pbr:3"], 10)
    assert r["per_source"] == [7, 3]
    assert (tmp_path / "m2" / "train" / "mix_manifest.json").read_bytes() == (tmp_path / "m1" / "train" / "mix_manifest.json").read_bytes()
    assert (tmp_path / "m2" / "train" / "000000" / "scene_gt.json").read_bytes() == \
        (tmp_path / "m1" / "train" / "000000" / "scene_gt.json").read_bytes()
    mix(tmp_path / "m3", [f"{a}:train_pbr:7", f"{b}:train_pbr:3"], 10, seed=5)
    assert (tmp_path / "m3" / "train" / "mix_manifest.json").read_bytes() != (tmp_path / "m1" / "train" / "mix_manifest.json").read_bytes()
    rep = validate_dataset(tmp_path / "m1")
    assert rep.errors == 0, [f.line() for f in rep.findings]
    with pytest.raises(HwangmodError, match="has 6 images but the mix needs"):
        mix(tmp_path / "m4", [f"{a}:train_pbr:1", f"{b}:train_pbr:9"], 10)


@pytest.mark.slow
def test_split_by_scene(sources, tmp_path, capsys):
    a = sources[0]
    out = tmp_path / "sp"
    assert main(["split", str(a), "--split", "train_pbr", "--into", "train:75", "val:25", "--out", str(out)]) == 0
    assert "train 3 scenes, val 1 scenes" in capsys.readouterr().out
    m = json.loads((out / "train" / "split_manifest.json").read_text())
    v = json.loads((out / "val" / "split_manifest.json").read_text())
    assert sorted([x["scene_id"] for x in m.values()] + [x["scene_id"] for x in v.values()]) == [0, 1, 2, 3]
    rep = validate_dataset(out)
    assert rep.errors == 0, [f.line() for f in rep.findings]
    out2 = tmp_path / "sp2"
    split_dataset(a, "train_pbr", {"train": 75, "val": 25}, out2)
    assert (out2 / "val" / "split_manifest.json").read_bytes() == (out / "val" / "split_manifest.json").read_bytes()
    assert main(["split", str(a), "--split", "train_pbr", "--into", "train:abc"]) == 2


def test_renderer_and_real_image_paths_annotate_alike(tmp_path):
    """Same poses, same annotation: the renderer's files (raster engine, no leaves or branches, so only
    fruit hide fruit) equal what the real-image path computes from the poses alone."""
    preset = (REPO / "scenes" / "volume.toml").read_text()
    preset = preset.replace("count = [12, 24]", "count = [0, 0]").replace("count = [0, 2]", "count = [0, 0]")
    (tmp_path / "no_leaves.toml").write_text(preset)
    job = write_job(tmp_path, "bare", scenes=1, views=3, width=128, height=96, extra='engine = "raster"\n')
    job.write_text(job.read_text().replace(str(REPO / "scenes" / "volume.toml"), str(tmp_path / "no_leaves.toml")))
    render_job(job, progress=False)
    dl = DatasetLayout(tmp_path / "out-bare")
    sl = dl.scene("train_pbr", 0)
    scene = load_scene(sl)
    _, models = load_models(dl.models_dir())
    hidden = 0
    for im in scene.im_ids:
        K = scene.camera[im]["cam_K"]
        poses = [(g["obj_id"], g["cam_R_m2c"], g["cam_t_m2c"]) for g in scene.gt[im]]
        assert len(poses) >= 6
        depth, index = label_poses(K, 128, 96, poses, models)
        got = annotate_image(K, 128, 96, poses, models, index, depth)
        seen = np.zeros((96, 128), bool)
        for g, inst in enumerate(got):
            assert inst.info == scene.gt_info[im][g]
            np.testing.assert_array_equal(inst.mask, images.load_mask(sl.mask(im, g)))
            np.testing.assert_array_equal(inst.mask_visib, images.load_mask(sl.mask_visib(im, g)))
            assert not (seen & inst.mask_visib).any()  # a pixel shows one fruit
            seen |= inst.mask_visib
            hidden += inst.info["visib_fract"] < 1.0
        # independent: with no occluders every pixel with depth shows exactly one fruit
        np.testing.assert_array_equal(seen, images.load_depth_raw(sl.depth(im)) > 0)
    assert hidden > 0  # fruit do hide fruit in this scene, so the index pass mattered
