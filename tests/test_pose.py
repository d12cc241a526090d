"""Data loader and the bundled EfficientPose: shapes and gradients, geometry, losses against the
evaluator, 6D augmentation against masks, a tiny overfit, checkpoints, determinism, bad input."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import write_job  # noqa: E402
from hwangmod.cli import main  # noqa: E402
from hwangmod.core.geometry import scale_intrinsics  # noqa: E402
from hwangmod.data import BopDataset, MixedDataset  # noqa: E402
from hwangmod.evaluate import pose_error as pe  # noqa: E402
from hwangmod.farm.runner import render_job  # noqa: E402
from hwangmod.pose.augment import augment_6d  # noqa: E402
from hwangmod.pose.geometry import axis_angle_to_matrix, project_centre, translation_from_centre  # noqa: E402
from hwangmod.pose.losses import stem_axis_loss, transformation_loss  # noqa: E402
from hwangmod.pose.model import EfficientPose, PoseConfig  # noqa: E402
from hwangmod.pose.predict import Predictor  # noqa: E402
from hwangmod.pose.train import Trainer  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("pose")
    job = write_job(d, "single", scenes=3, views=2, width=160, height=120, scene="single", extra='engine = "raster"\n')
    render_job(job, progress=False)
    return d / "out-single"


def test_heads_shapes_and_gradients():
    torch.manual_seed(0)
    for phi in (0, 1):
        m = EfficientPose(PoseConfig(phi=phi))
        x = torch.rand(2, 3, 96, 128)
        out = m(x)
        assert out["cls"].shape == (2, 2, 12, 16) and out["box"].shape == (2, 4, 12, 16)
        assert out["trans"].shape == (2, 3, 12, 16) and out["rot"].shape == (2, 3, 12, 16)
        # the initialisation the trainer relies on: the focal prior 0.01 everywhere, the identity rotation
        assert torch.allclose(torch.sigmoid(out["cls"]).mean(), torch.tensor(0.01), atol=0.005)
        assert torch.equal(out["rot"], torch.zeros_like(out["rot"]))
        loss = sum(v.float().pow(2).mean() + v.mean() for v in out.values())
        loss.backward()
        for name, p in m.named_parameters():
            assert p.grad is not None and torch.isfinite(p.grad).all(), name
    small, big = (sum(p.numel() for p in EfficientPose(PoseConfig(phi=k)).parameters()) for k in (0, 2))
    assert big > 1.5 * small and PoseConfig(phi=2).resolution == 192  # compound scaling


def test_decode_reads_the_heads_back_as_geometry():
    """Hand-set head outputs at one cell -> the class, score, centre pixel, depth, rotation and box that the
    head definitions imply (model docstring), computed here by hand."""
    import math

    from hwangmod.pose.predict import decode

    h, w = 12, 16
    out = {"cls": torch.full((1, 2, h, w), -9.0), "box": torch.zeros(1, 4, h, w), "trans": torch.zeros(1, 3, h, w),
           "rot": torch.zeros(1, 3, h, w)}
    out["cls"][0, 1, 3, 5] = 2.0
    out["trans"][0, :, 3, 5] = torch.tensor([0.25, -0.25, math.log(0.4)])
    out["rot"][0, :, 3, 5] = torch.tensor([0.0, 0.0, math.pi / 2])
    out["box"][0, :, 3, 5] = torch.tensor([math.log(2.0), math.log(1.0), math.log(2.0), math.log(3.0)])
    K = np.array([[100.0, 0, 63.5], [0, 100.0, 47.5], [0, 0, 1]])
    (o, score, box, R, t), = decode(out, K, min_score=0.5, class_obj_ids=(1, 2))
    assert o == 2 and score == pytest.approx(1 / (1 + math.exp(-2.0)), rel=1e-6)
    u, v = (5 + 0.5 + 0.25) * 8, (3 + 0.5 - 0.25) * 8  # 46, 26 px
    assert np.allclose(t, [(u - 63.5) / 100 * 400, (v - 47.5) / 100 * 400, 400.0], atol=1e-3)
    assert np.allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)
    cx, cy = 44.0, 28.0
    assert np.allclose(box, [cx - 16, cy - 8, cx + 16, cy + 24], atol=1e-4)
    assert decode(out, K, min_score=0.95) == []


def test_stem_axis_loss_hand_cases_and_it_turns_the_stem():
    """1 - cos of the stem tilt; blind to a spin about the stem; and where the symmetric point loss on a
    sphere barely sees a 71 deg tilt, this loss alone brings the stem back."""
    eye = torch.eye(3)[None].double()

    def R(aa):
        return axis_angle_to_matrix(torch.tensor([aa], dtype=torch.float64))

    assert stem_axis_loss(R([np.radians(60), 0, 0]), eye).item() == pytest.approx(0.5)
    assert stem_axis_loss(R([0, np.pi / 2, 0]), eye).item() == pytest.approx(1.0)
    assert stem_axis_loss(R([np.pi, 0, 0]), eye).item() == pytest.approx(2.0)
    assert stem_axis_loss(R([np.pi, 0, 0]), eye, sign_invariant=True).item() == pytest.approx(0.0, abs=1e-12)
    assert stem_axis_loss(R([0, 0, 2.0]), eye).item() == pytest.approx(0.0, abs=1e-12)
    sphere = torch.nn.functional.normalize(torch.randn(1, 400, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0)), dim=-1) * 30
    aa = torch.tensor([[1.2, 0.3, 0.0]], dtype=torch.float64, requires_grad=True)  # ~71 deg tilt
    adds = transformation_loss(axis_angle_to_matrix(aa), torch.zeros(1, 3).double(), eye, torch.zeros(1, 3).double(),
                               sphere, torch.tensor([True]))
    assert adds.item() < 0.05 * 60.0  # a 71 deg tilt: under 5 % of the diameter, the sampling's own spacing
    opt = torch.optim.Adam([aa], lr=0.05)
    for _ in range(150):
        opt.zero_grad()
        loss = stem_axis_loss(axis_angle_to_matrix(aa), eye).sum()
        loss.backward()
        opt.step()
    tilt = np.degrees(np.arccos(axis_angle_to_matrix(aa.detach())[0, 2, 2].item()))
    assert tilt < 2.0, tilt


def test_translation_from_centre_is_the_pinhole_inverse():
    g = torch.Generator().manual_seed(0)
    t = torch.cat([torch.rand(50, 2, generator=g) * 200 - 100, torch.rand(50, 1, generator=g) * 800 + 100], 1).double()
    K = torch.tensor([[615.0, 0, 319.5], [0, 612.0, 239.5], [0, 0, 1]], dtype=torch.float64).expand(50, 3, 3)
    uv = project_centre(t, K)
    assert torch.allclose(translation_from_centre(uv, t[:, 2], K), t, atol=1e-9)
    u = 615.0 * t[:, 0] / t[:, 2] + 319.5  # the pinhole model written out
    assert torch.allclose(uv[:, 0], u)


def test_transformation_loss_equals_evaluator_add_and_adds():
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 30, (200, 3))
    R1, R2 = (pe._axis_rotation(a, rng.normal(size=3)) for a in (0.4, 1.1))
    t1, t2 = np.array([5.0, -3, 500]), np.array([0.0, 4, 520])
    T = lambda a: torch.tensor(np.asarray(a), dtype=torch.float64)[None]  # noqa: E731
    P = torch.tensor(pts)[None]
    add = transformation_loss(T(R1), T(t1), T(R2), T(t2), P, torch.tensor([False]))
    adds = transformation_loss(T(R1), T(t1), T(R2), T(t2), P, torch.tensor([True]))
    assert float(add) == pytest.approx(pe.add(R1, t1, R2, t2, pts))
    assert float(adds) == pytest.approx(pe.adi(R1, t1, R2, t2, pts))
    aa = torch.tensor([[0.3, -0.2, 0.9]], dtype=torch.float64)
    assert np.allclose(axis_angle_to_matrix(aa)[0].numpy(), pe._axis_rotation(np.linalg.norm(aa), aa[0].numpy()))


def test_6d_augmentation_keeps_the_model_on_the_warped_mask(ds):
    from hwangmod.bop.ply import read_ply_strict

    data = BopDataset(ds, "train_pbr", masks=True)
    checked = 0
    for k in range(len(data)):
        it = data[k]
        for g in range(len(it["obj_ids"])):
            if it["visib_fract"][g] < 0.5 or it["masks"][g].sum() < 200:
                continue
            m = read_ply_strict(ds / "models" / f"obj_{it['obj_ids'][g]:06d}.ply")
            for ang, sc in ((25.0, 1.15), (-40.0, 0.9)):
                _, R2, t2, masks = augment_6d(it["image"], it["K"], it["R"], it["t"], ang, sc, it["masks"])
                P = m.vertices @ R2[g].T + t2[g]
                uv = P @ it["K"].T
                uv = np.rint(uv[:, :2] / uv[:, 2:3]).astype(int)
                H, W = masks[g].shape
                ok = (uv[:, 0] >= 1) & (uv[:, 0] < W - 1) & (uv[:, 1] >= 1) & (uv[:, 1] < H - 1)
                mk = masks[g]
                hit = np.zeros(ok.sum(), bool)
                for dv in (-1, 0, 1):
                    for du in (-1, 0, 1):
                        hit |= mk[uv[ok, 1] + dv, uv[ok, 0] + du]
                assert hit.mean() > 0.95, (k, g, ang, hit.mean())
                checked += 1
    assert checked >= 2


def test_dataset_resize_filters_and_mixing(ds):
    full = BopDataset(ds, "train_pbr")
    small = BopDataset(ds, "train_pbr", size=(80, 60), masks=True)
    a, b = full[0], small[0]
    assert b["image"].shape == (60, 80, 3) and b["masks"].shape[1:] == (60, 80)
    assert np.allclose(b["K"], scale_intrinsics(a["K"], 0.5, 0.5)) and b["K"][0, 2] == pytest.approx(0.5 * (a["K"][0, 2] + 0.5) - 0.5)
    # expected from the JSON files read by hand: images with a visible instance of each class
    scene_dirs = sorted(d for d in (ds / "train_pbr").iterdir() if d.is_dir())
    shown = {1: [], 2: []}
    n_images = 0
    for sd in scene_dirs:
        sgt = json.loads((sd / "scene_gt.json").read_text())
        info = json.loads((sd / "scene_gt_info.json").read_text())
        for im in sorted(sgt, key=int):
            n_images += 1
            for c in shown:
                if any(g["obj_id"] == c and i["visib_fract"] > 0 for g, i in zip(sgt[im], info[im])):
                    shown[c].append((int(sd.name), int(im)))
    assert len(full) == n_images and shown[1]
    for c in (1, 2):
        kept = BopDataset(ds, "train_pbr", classes=[c])  # without skip_empty every image stays
        assert len(kept) == n_images and all(set(kept[i]["obj_ids"]) <= {c} for i in range(len(kept)))
        if not shown[c]:
            continue
        only = BopDataset(ds, "train_pbr", classes=[c], skip_empty=True)
        assert [(it[0].scene_id, it[1]) for it in only.items] == shown[c]
        assert all(set(only[i]["obj_ids"]) == {c} for i in range(len(only)))
    t = full.to_torch(a)
    assert t["image"].shape == (3, 120, 160) and t["image"].dtype == torch.float32
    mix = MixedDataset([(full, 7), (small, 3)], length=20, seed=1)
    src = [j for j, _ in mix.index]
    assert src.count(0) == 14 and src.count(1) == 6
    assert MixedDataset([(full, 7), (small, 3)], length=20, seed=1).index == mix.index


def test_training_box_target_is_the_evaluators_projected_box():
    """encode()'s box target decodes to the box of the model points projected by hand (pixel centres, no
    +1, points behind the camera dropped): the box hwangmod.core.boxes gives the evaluators and the tracker."""
    from hwangmod.core.boxes import projected_box
    from hwangmod.pose.model import STRIDE
    from hwangmod.pose.train import ModelPoints, encode

    rng = np.random.default_rng(4)
    pts = rng.normal(0, 25, (64, 3))
    K = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
    R, t = pe._axis_rotation(0.7, [0.2, 1.0, 0.3]), np.array([4.0, -6.0, 400.0])
    P = pts @ R.T + t
    uv = P[:, :2] / P[:, 2:3] * 150.0 + [79.5, 59.5]
    want = [uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]
    assert np.allclose(projected_box(K, R, t, pts), want, atol=1e-9)
    mp = ModelPoints({1: pts}, {1: 60.0}, {1: False})
    enc = encode({"K": K, "obj_ids": [1], "R": [R], "t": [t], "visib_fract": [0.9]}, 160, 120, mp, 2)
    (e,) = [e for e in enc["inst"] if e["centre"]]
    j, i = e["cell"]
    cx, cy = (i + 0.5) * STRIDE, (j + 0.5) * STRIDE
    d = np.exp(e["box"]) * STRIDE
    assert np.allclose([cx - d[0], cy - d[1], cx + d[2], cy + d[3]], want, atol=1e-9)
    # a model reaching behind the camera: only the points in front make the box
    t_near = np.array([0.0, 0.0, 20.0])
    front = (pts @ R.T + t_near)[:, 2] > 0
    assert 0 < front.sum() < len(pts)
    assert np.allclose(projected_box(K, R, t_near, pts), projected_box(K, R, t_near, pts[front]))


@pytest.mark.slow
def test_tiny_overfit_recovers_training_poses(ds, tmp_path):
    tr = Trainer(ds, "train_pbr", phi=0, out=tmp_path / "run", seed=0, batch=6, lr=3e-3, threads=1, augment=False, stem_ratio=0,
                 progress=False)
    h = tr.fit(epochs=120)
    assert h[-1]["loss"] < 0.35 * h[0]["loss"], (h[0]["loss"], h[-1]["loss"])
    pred = Predictor(tmp_path / "run", min_score=0.2)
    data = BopDataset(ds, "train_pbr")
    errs, stems, correct, n = [], [], 0, 0
    for k in range(len(data)):
        it = data[k]
        g = int(np.argmax(it["visib_fract"]))
        u, v = project_centre(torch.tensor(it["t"][g]), torch.tensor(it["K"])).tolist()
        if it["visib_fract"][g] < 0.3 or not (0 <= u < 160 and 0 <= v < 120):
            continue  # not a training target (hidden, or centre outside the image)
        n += 1
        dets = pred.predict(it["image"], it["K"])
        assert dets, k
        d = min(dets, key=lambda d: np.linalg.norm(d.t - it["t"][g]))
        errs.append(np.linalg.norm(d.t - it["t"][g]))
        stems.append(np.degrees(np.arccos(np.clip(d.R[:, 2] @ it["stem_axis"][g], -1, 1))))
        correct += d.obj_id == it["obj_ids"][g]
    assert n >= 3 and correct == n
    # measured ~1-2 mm; the bound leaves room for other CPUs' floating point
    assert np.median(errs) < 8.0 and max(errs) < 25.0, errs
    # the stem loss makes the rotation head learn the stem (a random axis: median 90 deg)
    assert np.median(stems) < 10.0, stems  # measured 1.7-2.3 deg


def test_checkpoint_round_trip_resume_and_determinism(ds, tmp_path):
    a = Trainer(ds, "train_pbr", out=tmp_path / "a", seed=3, batch=4, progress=False)
    a.fit(epochs=2)
    b = Trainer(ds, "train_pbr", out=tmp_path / "b", seed=3, batch=4, progress=False)
    b.fit(epochs=2, stop_after=1)  # interrupted after epoch 1
    c = Trainer(ds, "train_pbr", out=tmp_path / "b", seed=3, batch=4, progress=False)
    c.load(tmp_path / "b" / "last.pt")
    c.fit(epochs=2)
    for (n, p), (_, q) in zip(a.model.state_dict().items(), c.model.state_dict().items()):
        assert torch.equal(p, q), n  # 2 epochs == 1 epoch + resume + 1 epoch
    x = torch.rand(1, 3, *a.size[::-1])
    a.model.eval()
    p = Predictor(tmp_path / "a")
    with torch.no_grad():
        assert torch.equal(a.model(x)["trans"], p.model(x)["trans"])


def test_train_steps_is_exact_and_crop_reaches_the_trainer(ds, tmp_path, capsys):
    assert main(["train", str(ds), "--out", str(tmp_path / "r"), "--steps", "5", "--batch", "2", "--crop", "96x64",
                 "--phi", "1"]) == 0
    ck = torch.load(tmp_path / "r" / "final.pt", weights_only=False)
    assert ck["step"] == 5 and ck["epoch"] == 2  # 6 images, batches of 2: 3 steps per epoch
    assert tuple(ck["size"]) == (160, 128)  # the whole input is kept for prediction
    assert "windows of 96x64" in capsys.readouterr().out


@pytest.mark.parametrize("argv,msg", [
    (["train", "/nonexistent", "--out", "{tmp}/r"], "dataset folder not found"),
    (["train", "{ds}", "--split", "test", "--out", "{tmp}/r"], "split 'test' not found"),
    (["train", "{ds}", "--out", "{tmp}/r", "--epochs", "0"], "--epochs >= 1"),
    (["train", "{ds}", "--out", "{tmp}/r", "--steps", "0"], "--steps >= 1"),
    (["train", "{ds}", "--out", "{tmp}/r", "--crop", "100x64"], "--crop must be multiples of 32"),
    (["predict", "{tmp}/missing-run", "{ds}", "--out", "{tmp}/x.csv"], "checkpoint not found"),
    (["e2e", "--budget-min", "0", "--out", "{tmp}/e"], "--budget-min must be positive"),
])
def test_bad_input_one_line_exit_2(ds, tmp_path, capsys, argv, msg):
    rc = main([a.replace("{ds}", str(ds)).replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err


def test_empty_split_after_filters(ds):
    from hwangmod.core.errors import HwangmodError

    with pytest.raises(HwangmodError, match="no images"):
        BopDataset(ds, "train_pbr", min_visib_fract=1.01, skip_empty=True)
