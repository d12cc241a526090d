"""RGB-D pose (issue 16): the depth fit against analytic spheres and ellipsoids (with noise, holes and a
leaf in front), the input tensor's layout, depth under 6D augmentation, RGB-D training and prediction,
devices (CUDA only where present), DataLoader workers, the paper preset and the held-out split."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import write_job  # noqa: E402
from hwangmod.cli import main  # noqa: E402
from hwangmod.core.errors import HwangmodError  # noqa: E402
from hwangmod.data import BopDataset  # noqa: E402
from hwangmod.farm.runner import render_job  # noqa: E402
from hwangmod.pose.augment import augment_6d  # noqa: E402
from hwangmod.pose.depth_fit import fit_translation, radius_along  # noqa: E402
from hwangmod.pose.inputs import network_input  # noqa: E402
from hwangmod.pose.predict import Predictor  # noqa: E402
from hwangmod.pose.train import Trainer, held_out_scenes, resolve_device  # noqa: E402
from hwangmod.sensor.depth_noise import realsense_d435  # noqa: E402

torch.set_num_threads(1)
K = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
W, H = 160, 120
AXES = np.array([32.0, 31.0, 28.0])  # a slightly oblate fruit, semi-axes in mm (model frame)


def rot(axis, deg):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, float) / np.linalg.norm(axis)).as_matrix()


def ellipsoid_depth(R, t, axes=AXES, K=K):
    """Planar depth (mm, 0 = miss) of the ellipsoid x^T diag(1/a^2) x = 1 posed by (R, t): ray casting."""
    ys, xs = np.mgrid[0:H, 0:W]
    d = np.stack([xs, ys, np.ones_like(xs)], -1).reshape(-1, 3).astype(float) @ np.linalg.inv(K).T  # z = 1 rays
    dm, om = d @ R, -R.T @ t  # ray and camera origin in the model frame
    A = np.diag(1.0 / np.asarray(axes) ** 2)
    a = np.einsum("ni,ij,nj->n", dm, A, dm)
    b = 2 * dm @ A @ om
    c = om @ A @ om - 1
    disc = b * b - 4 * a * c
    s = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0.0)  # first hit; z = s (rays have z = 1)
    return np.where(disc > 0, s, 0.0).reshape(H, W)


def ellipsoid_points(axes=AXES, n=2000, seed=0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.linalg.norm(v / np.asarray(axes, float), axis=1, keepdims=True)


def test_radius_along_a_sphere_and_an_ellipsoid():
    pts = ellipsoid_points(axes=(30.0, 30.0, 30.0))
    assert abs(radius_along(pts, np.array([0.3, -0.2, 1.0])) - 30.0) < 1e-9
    e = ellipsoid_points()
    assert abs(radius_along(e, np.array([0, 0, 1.0]), angle_deg=5) - 28.0) < 0.2
    assert abs(radius_along(e, np.array([1.0, 0, 0]), angle_deg=5) - 32.0) < 0.2


@pytest.mark.parametrize("R_deg,t", [(0, [0.0, 0.0, 400.0]), (40, [60.0, -30.0, 300.0]), (75, [-50.0, 40.0, 550.0])])
def test_depth_fit_recovers_the_centre_from_an_analytic_surface(R_deg, t):
    R, t = rot([1, 2, 0.5], R_deg), np.array(t)
    depth = ellipsoid_depth(R, t)
    pts = ellipsoid_points()
    d0 = t / np.linalg.norm(t)
    side = np.cross(d0, [0.0, 1.0, 0.0])
    side *= 3.0 / np.linalg.norm(side)
    for scale in (0.95, 1.04):  # the network's length wrong by 5 % (~20 mm)
        t1, used = fit_translation(depth, K, R, t * scale, pts, lateral=False)
        assert used
        # along the ray only: exact for a sphere; for this ellipsoid the radius along the ray is a local
        # mean: within 1.5 mm; the direction is kept
        assert np.linalg.norm(t1 - t) < 1.5, (np.linalg.norm(t1 - t), np.linalg.norm(t * scale - t))
        assert np.allclose(t1 / np.linalg.norm(t1), d0)
        # and the direction 3 mm off as well (about a pixel): the 3D sphere fit takes out most of both
        # (a sphere fitted to this oblate surface: within 2 mm of the centre, from ~20 mm)
        t2, used = fit_translation(depth, K, R, t * scale + side, pts)
        assert used and np.linalg.norm(t2 - t) < 2.0, np.linalg.norm(t2 - t)


def test_depth_fit_is_exact_for_a_sphere_and_survives_noise_holes_and_a_leaf():
    sphere = (30.0, 30.0, 30.0)
    R, t = np.eye(3), np.array([20.0, 10.0, 450.0])
    depth = ellipsoid_depth(R, t, sphere)
    pts = ellipsoid_points(sphere)
    t1, used = fit_translation(depth, K, R, t * 1.05 + [4.0, -2.0, 0.0], pts)
    assert used and np.linalg.norm(t1 - t) < 1e-6  # length and direction both exact for a sphere
    noisy = realsense_d435(depth, K[0, 0], np.random.default_rng(0))
    assert (noisy == 0).any() and (noisy[depth > 0] != depth[depth > 0]).any()
    t2, used = fit_translation(noisy, K, R, t * 1.05, pts)
    assert used and np.linalg.norm(t2 - t) < 1.5  # sigma_z at 450 mm, 150 px, 50 mm: 2.2 mm per pixel
    leaf = depth.copy()
    u, v = (K @ t)[:2] / t[2]
    leaf[int(v) - 3:int(v) + 1, :] = np.where(leaf[int(v) - 3:int(v) + 1, :] > 0, 300.0, 0.0)  # a leaf band in front
    t3, used = fit_translation(leaf, K, R, t * 1.05, pts)
    assert used and np.linalg.norm(t3 - t) < 1.0


def test_depth_fit_keeps_the_network_t_without_enough_depth():
    R, t = np.eye(3), np.array([0.0, 0.0, 400.0])
    pts = ellipsoid_points()
    assert fit_translation(np.zeros((H, W)), K, R, t, pts) == (pytest.approx(t), False)
    far = ellipsoid_depth(R, t * 2.0)  # surface twice as far: a change over 25 % is refused
    t1, used = fit_translation(far, K, R, t, pts)
    assert not used and np.array_equal(t1, t)


@pytest.mark.parametrize("factor,used", [(1.14, True), (0.86, True), (1.16, False), (0.84, False)])
def test_depth_fit_gate_is_15_percent_of_the_network_length(factor, used):
    """The surface is where geometry puts it; the network's |t0| is off by a factor. Within the gate
    (|s - s0| <= 15 % of s0 at 400 mm, i.e. 60 mm > the 30 mm floor) the fit moves t onto the true centre
    (exact for a sphere); outside it the network's t is kept."""
    sphere = (30.0, 30.0, 30.0)
    R, t = np.eye(3), np.array([15.0, -10.0, 400.0 * factor])
    t0 = t / factor  # same ray, length 400 mm-ish: |t - t0| = |factor - 1| * |t0|
    depth = ellipsoid_depth(R, t, sphere)
    t1, ok = fit_translation(depth, K, R, t0, ellipsoid_points(sphere), lateral=False)
    assert ok is used
    if used:
        assert np.linalg.norm(t1 - t) < 1e-6 < np.linalg.norm(t0 - t)  # moved onto the GT
    else:
        assert np.array_equal(t1, t0)


def test_network_input_layout_and_refusals():
    img = np.full((4, 5, 3), 255, np.uint8)
    d = np.zeros((4, 5), np.float32)
    d[1, 2] = 750.0
    x = network_input(img, d, "rgbd")
    assert x.shape == (5, 4, 5) and x.dtype == np.float32
    assert np.all(x[:3] == 1.0) and x[3, 1, 2] == 0.75 and x[4].sum() == 1 and x[4, 1, 2] == 1
    assert network_input(img, None, "rgb").shape == (3, 4, 5)
    with pytest.raises(HwangmodError, match="needs a depth image"):
        network_input(img, None, "rgbd")
    with pytest.raises(HwangmodError, match="differ in size"):
        network_input(img, d[:3], "rgbd")


def test_depth_turns_with_the_image_and_the_pose():
    R, t = rot([0, 1, 0], 20), np.array([30.0, -20.0, 400.0])
    depth = ellipsoid_depth(R, t)
    img = np.dstack([(depth > 0).astype(np.uint8) * 200] * 3)
    out, R2, t2, _, d2 = augment_6d(img, K, R[None], t[None], 25.0, 1.0, depth=depth)
    want = ellipsoid_depth(R2[0], t2[0])  # the rotated pose's own depth image
    both = (d2 > 0) & (want > 0)
    assert both.sum() > 0.9 * (want > 0).sum()
    assert np.median(np.abs(d2[both] - want[both])) < 0.5  # nearest-neighbour resampling only


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("rgbd")
    job = write_job(d, "single", scenes=4, views=2, width=W, height=H, scene="single",
                    extra='engine = "raster"\n[depth_noise]\nenabled = true\n')
    render_job(job, progress=False)
    return d / "out-single"


def test_dataset_reads_noisy_depth_and_exact_on_request(ds):
    noisy = BopDataset(ds, "train_pbr", depth="auto")[0]["depth"]
    exact = BopDataset(ds, "train_pbr", depth="exact")[0]["depth"]
    assert noisy.shape == exact.shape == (H, W)
    assert (noisy != exact).any() and ((noisy == 0) & (exact > 0)).any()  # noise and holes
    small = BopDataset(ds, "train_pbr", depth="noisy", size=(80, 60))[0]["depth"]
    assert small.shape == (60, 80) and set(np.unique(small)) <= set(np.unique(noisy))  # nearest: no blended depths
    with pytest.raises(HwangmodError, match="depth must be"):
        BopDataset(ds, "train_pbr", depth="lidar")


def test_rgbd_training_and_prediction_with_depth(ds, tmp_path):
    tr = Trainer(ds, "train_pbr", phi=0, out=tmp_path / "run", seed=0, batch=4, threads=1, progress=False, input="rgbd",
                 device="cpu")
    assert tr.device == "cpu" and tr.model.backbone.stem[0].in_channels == 5 and not tr.amp
    x, hm, inst = tr._batch(range(4))
    assert x.shape == (4, 5, *tr.size[::-1]) and inst
    h = tr.fit(epochs=2)
    assert len(h) == 2 and np.isfinite(h[-1]["loss"])
    p = Predictor(tmp_path / "run", min_score=0.0)
    it = BopDataset(ds, "train_pbr", depth="auto")[0]
    assert p.needs_depth
    with pytest.raises(HwangmodError, match="needs a depth image"):
        p.predict(it["image"], it["K"])
    dets = p.predict(it["image"], it["K"], it["depth"])
    assert dets and all(np.isfinite(d.t).all() for d in dets)
    p.depth_fit = False
    raw = p.predict(it["image"], it["K"], it["depth"])
    assert [d.score for d in raw] == [d.score for d in dets]  # the fit moves t only


def test_loader_workers_give_the_same_batches(ds, tmp_path):
    a = Trainer(ds, "train_pbr", out=tmp_path / "a", seed=5, batch=3, progress=False, input="rgbd", workers=0)
    b = Trainer(ds, "train_pbr", out=tmp_path / "b", seed=5, batch=3, progress=False, input="rgbd", workers=2)
    xa, ha, ia = a._batch([4, 1, 6], epoch=3)
    xb, hb, ib = b._batch([4, 1, 6], epoch=3)
    assert torch.equal(xa, xb) and torch.equal(ha, hb)
    assert [(i[0], i[1]["cell"]) for i in ia] == [(i[0], i[1]["cell"]) for i in ib]


def test_held_out_scenes_are_seeded_and_by_scene(ds, tmp_path):
    ids = list(range(10))
    v = held_out_scenes(ids, 0.2, 0)
    assert len(v) == 2 and v == held_out_scenes(ids, 0.2, 0) and set(v) <= set(ids)
    assert held_out_scenes(ids, 0.0, 0) == [] and held_out_scenes([3], 0.5, 0) == []
    tr = Trainer(ds, "train_pbr", out=tmp_path / "r", seed=0, batch=4, progress=False, val_fraction=0.25)
    split = json.loads((tmp_path / "r" / "split.json").read_text())
    assert split["val_scenes"] == tr.val_scenes and len(tr.val_scenes) == 1
    assert {it[0].scene_id for it in tr.ds.items}.isdisjoint(tr.val_scenes)
    assert len(tr.ds) + len(tr.val_ds) == len(BopDataset(ds, "train_pbr"))
    h = tr.fit(epochs=1)
    assert np.isfinite(h[0]["val_loss"])


def test_unknown_input_is_refused(ds, tmp_path):
    with pytest.raises(HwangmodError, match="--input must be one of rgb, rgbd"):
        Trainer(ds, "train_pbr", out=tmp_path / "x", input="lidar")


def test_device_choice():
    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(HwangmodError, match="sees no CUDA GPU"):
            resolve_device("cuda")
    with pytest.raises(HwangmodError, match="auto, cpu or cuda"):
        resolve_device("tpu")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU here (torch.cuda.is_available() is False)")
def test_cuda_training_with_mixed_precision(ds, tmp_path):
    tr = Trainer(ds, "train_pbr", out=tmp_path / "cuda", seed=0, batch=4, progress=False, input="rgbd", device="cuda")
    assert tr.amp and tr.workers >= 1 and next(tr.model.parameters()).is_cuda
    h = tr.fit(epochs=2)
    assert np.isfinite(h[-1]["loss"]) and h[-1]["loss"] < h[0]["loss"] * 1.5
    p = Predictor(tmp_path / "cuda", device="cuda", min_score=0.0)
    it = BopDataset(ds, "train_pbr", depth="auto")[0]
    on_gpu = p.predict(it["image"], it["K"], it["depth"])
    on_cpu = Predictor(tmp_path / "cuda", device="cpu", min_score=0.0).predict(it["image"], it["K"], it["depth"])
    assert on_gpu and len(on_gpu) == len(on_cpu)  # min_score 0: every heatmap peak, the same peaks
    for a, b in zip(on_gpu, on_cpu):
        assert a.obj_id == b.obj_id and abs(np.linalg.det(a.R) - 1) < 1e-4 and np.isfinite(a.t).all()
        assert np.allclose(a.R, b.R, atol=1e-3) and np.linalg.norm(a.t - b.t) < 1.0  # the same weights, fp32 both


def test_train_paper_preset_and_held_out_predict(ds, tmp_path, capsys):
    run = tmp_path / "paper"
    assert main(["train", str(ds), "--split", "train_pbr", "--preset", "paper", "--epochs", "1", "--batch", "4",
                 "--out", str(run), "--device", "cpu"]) == 0
    out = capsys.readouterr().out
    assert "training on cpu" in out and "512x384" in out and "held out" in out
    ck = torch.load(run / "final.pt", map_location="cpu", weights_only=False)
    assert ck["config"]["phi"] == 0 and ck["config"]["long_side"] == 512 and tuple(ck["size"]) == (512, 384)
    csv = tmp_path / "held.csv"
    assert main(["predict", str(run), str(ds), "--split", "train_pbr", "--held-out", "--out", str(csv),
                 "--min-score", "0"]) == 0
    val = set(json.loads((run / "split.json").read_text())["val_scenes"])
    assert len(val) == 1 and "in 2 images" in capsys.readouterr().out  # 1 of 4 scenes held out, 2 views each
    rows = csv.read_text().splitlines()[1:]
    assert rows and {int(r.split(",")[0]) for r in rows} <= val


@pytest.mark.parametrize("argv,msg", [
    (["train", "{ds}", "--split", "train_pbr", "--out", "{tmp}/r", "--val", "1.5"], "0 <= --val < 1"),
    (["train", "{ds}", "--split", "train_pbr", "--out", "{tmp}/r", "--device", "cuda"], "sees no CUDA GPU"),
    (["predict", "{tmp}/norun", "{ds}", "--out", "{tmp}/x.csv", "--held-out"], "no split.json"),
])
def test_bad_input_one_line(ds, tmp_path, capsys, argv, msg):
    if "cuda" in argv and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    argv = [a.format(ds=ds, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hwangmod: error:") and msg in err and "\n" not in err
