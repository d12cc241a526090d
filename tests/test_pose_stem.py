"""The stem stage (hwangmod/pose/stem_stage.py): its frames against the pinhole projection, the rotation
that aligns a pose with a predicted axis, and a small net that learns an axis drawn into synthetic crops."""

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hwangmod.core.geometry import project_cam  # noqa: E402
from hwangmod.pose import stem_stage as st  # noqa: E402

torch.set_num_threads(1)
K = np.array([[180.0, 0.0, 79.5], [0.0, 180.0, 59.5], [0.0, 0.0, 1.0]])


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _proj(p):
    return project_cam(K, np.asarray(p, float).reshape(1, 3))[0][0]


def test_ray_frame_is_a_rotation_along_the_back_projected_ray():
    uv = np.array([[79.5, 59.5], [10.0, 100.0], [150.0, 3.0]])
    F = st.ray_frame(K, uv)
    assert np.allclose(F[0], np.eye(3))  # the principal point's ray is the camera's z
    for f, (u, v) in zip(F, uv):
        assert np.allclose(f.T @ f, np.eye(3), atol=1e-12) and math.isclose(np.linalg.det(f), 1.0)
        p = f[:, 2] * 400.0  # a point on the frame's z projects back onto the pixel
        assert np.allclose(_proj(p), [u, v], atol=1e-9)
        # x is the camera's x made orthogonal to the ray: in the plane of the two, on x's side
        assert abs(np.linalg.det(np.stack([f[:, 0], [1.0, 0.0, 0.0], f[:, 2]]))) < 1e-12 and f[0, 0] > 0


@pytest.mark.parametrize("angle,flip", [(0.0, False), (37.0, False), (-120.0, True), (90.0, True), (180.0, False)])
def test_crop_axis_follows_the_projected_stem_in_the_turned_and_mirrored_crop(angle, flip):
    """For a fruit on the principal ray the stem point t + ε a projects, in the crop that crop_affine
    makes, in the direction of the x, y of axis_in_crop(a): computed through the pinhole model, by hand."""
    rng = np.random.default_rng(int(angle) % 360 + 7 * flip)
    t = np.array([0.0, 0.0, 500.0])
    c = _proj(t)
    M = st.crop_affine(c, 40.0, angle, flip)
    assert np.allclose(M @ np.r_[c, 1.0], [(st.CROP - 1) / 2] * 2)  # the centre lands in the crop's centre
    for _ in range(20):
        a = _unit(rng.normal(size=3))
        d = M @ np.r_[_proj(t + 0.01 * a), 1.0] - M @ np.r_[c, 1.0]  # the stem's direction on the crop
        ac = st.axis_in_crop(a, angle, flip)
        assert math.isclose(np.linalg.norm(ac), 1.0)
        cos = d @ ac[:2] / (np.linalg.norm(d) * np.linalg.norm(ac[:2]))
        assert cos > 0.9999, (angle, flip, a, cos)
        assert math.isclose(ac[2], a[2])  # along the ray: neither turning nor mirroring changes it


def test_axis_in_ray_frame_matches_the_projection_off_the_principal_point():
    """Off the principal ray, the ray frame's x, y still say where the stem goes on screen (to a degree)."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        t = np.array([rng.uniform(-150, 150), rng.uniform(-110, 110), rng.uniform(400, 900)])
        a = _unit(rng.normal(size=3))
        if np.linalg.norm(a[:2]) < 0.3:
            continue
        c = _proj(t)
        d = _proj(t + 0.01 * a) - c
        ar = st.ray_frame(K, c)[0].T @ a
        cos = d @ ar[:2] / (np.linalg.norm(d) * np.linalg.norm(ar[:2]))
        assert cos > math.cos(math.radians(3.0)), cos


def test_align_rotation_is_the_smallest_turn_onto_the_axis():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    for k in range(20):
        R = Rotation.random(random_state=k).as_matrix()
        v = _unit(rng.normal(size=3)) if k else -R[:, 2]  # k = 0: the opposite axis
        R2 = st.align_rotation(R, v * 3.0)
        assert np.allclose(R2.T @ R2, np.eye(3), atol=1e-9) and math.isclose(np.linalg.det(R2), 1.0)
        assert np.allclose(R2[:, 2], v, atol=1e-9)
        turn = Rotation.from_matrix(R2 @ R.T).magnitude()
        assert math.isclose(turn, math.acos(np.clip(R[:, 2] @ v, -1, 1)), abs_tol=1e-6)


class _DotFruit:
    """Synthetic full-resolution items: a disk (the fruit) whose dark dot marks where its stem points
    (the projected stem point, on the near side), the items a BopDataset gives (image, K, boxes, stem_axis,
    visib_fract)."""

    def __init__(self, n, seed):
        rng = np.random.default_rng(seed)
        self.items = []
        for _ in range(n):
            import cv2

            img = np.full((120, 160, 3), (90, 140, 200), np.uint8)
            t = np.array([rng.uniform(-60, 60), rng.uniform(-40, 40), rng.uniform(450, 600)])
            a = _unit(rng.normal(size=3))
            a[2] = -abs(a[2])  # facing the camera: the dot is visible
            c, r = _proj(t), 180.0 * 32.0 / t[2]
            cv2.circle(img, (int(round(c[0])), int(round(c[1]))), int(round(r)), (40, 170, 230), -1, cv2.LINE_AA)
            s = _proj(t + 32.0 * a)
            cv2.circle(img, (int(round(s[0])), int(round(s[1]))), 2, (20, 60, 10), -1, cv2.LINE_AA)
            self.items.append({"image": img, "K": K, "boxes": np.array([[c[0] - r, c[1] - r, c[0] + r, c[1] + r]]),
                               "stem_axis": a[None], "visib_fract": np.array([1.0])})

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def _screen_error_deg(net, data):
    err = []
    for it in data.items:
        p = net.predict_axes(it["image"], K, it["boxes"])[0]
        a = it["stem_axis"][0]
        err.append(abs((math.degrees(math.atan2(p[1], p[0]) - math.atan2(a[1], a[0])) + 180) % 360 - 180))
    return float(np.median(err))


def test_stem_stage_learns_an_axis_it_can_see():
    """Trained on 60 synthetic fruit whose dot marks the stem, the stage finds the on-screen stem direction
    of 30 new ones (median < 30 deg); untrained, it is at chance (a random direction: 90 deg)."""
    train, test = _DotFruit(60, 0), _DotFruit(30, 1)
    untrained, info0 = st.train_stem(train, 0, seed=0)
    assert info0["steps"] == 0 and info0["samples"] == 60
    assert _screen_error_deg(untrained, test) > 50
    net, info = st.train_stem(train, 120, seed=0, batch=32)
    assert info["steps"] == 120 and info["loss"] < 0.6
    assert _screen_error_deg(net, test) < 30


def test_trainer_writes_the_stem_stage_and_the_predictor_turns_poses_onto_it(tmp_path):
    """Trainer.fit trains the stage after the detector (stem_ratio steps per step) into stem.pt; the
    predictor's R then carries the stage's axis at each detection's box (recomputed here from stem.pt), and
    a run trained without the stage (stem_ratio 0) has no stem.pt and keeps the rotation head's R."""
    from conftest import write_job
    from hwangmod.farm.runner import render_job
    from hwangmod.pose.predict import Predictor
    from hwangmod.pose.stem_stage import STEM_FILE
    from hwangmod.pose.train import Trainer, load_checkpoint

    job = write_job(tmp_path, "single", scenes=2, views=2, width=160, height=120, scene="single",
                    extra='engine = "raster"\n')
    render_job(job, progress=False)
    ds = tmp_path / "out-single"
    tr = Trainer(ds, "train_pbr", phi=0, out=tmp_path / "run", seed=0, batch=2, progress=False, stem_ratio=1.5)
    tr.fit(epochs=1)
    assert tr.step == 2 and tr.stem_info["steps"] == 3 and (tmp_path / "run" / STEM_FILE).exists()
    net = st.StemNet()
    net.load_state_dict(load_checkpoint(tmp_path / "run" / STEM_FILE)["model"])
    from hwangmod.data import BopDataset

    it = BopDataset(ds, "train_pbr")[0]
    pred = Predictor(tmp_path / "run", min_score=0.0)
    dets = pred.predict(it["image"], it["K"])
    assert dets and pred.stem is not None
    want = net.predict_axes(it["image"], it["K"], [d.box for d in dets])
    for d, a in zip(dets, want):
        assert np.allclose(d.R[:, 2], a, atol=1e-5) and np.allclose(d.R.T @ d.R, np.eye(3), atol=1e-6)
    tr0 = Trainer(ds, "train_pbr", phi=0, out=tmp_path / "run", seed=0, batch=2, progress=False, stem_ratio=0)
    tr0.fit(epochs=1)
    assert not (tmp_path / "run" / STEM_FILE).exists() and Predictor(tmp_path / "run").stem is None
