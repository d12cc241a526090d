"""Stem ground truth (hwangmod.bop.stem): hand-computed axes and angles, and the keys BopDataset and the
evaluator derive from the pose and the model, checked against the rendered masks and the model's vertices."""

import numpy as np
import pytest

from hwangmod.bop import stem
from hwangmod.data import BopDataset
from hwangmod.evaluate.data import load_split
from hwangmod.farm.runner import render_job
from tests.conftest import write_job


def rot_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_stem_axis_and_point_of_a_known_tilt():
    # a fruit tilted 30 deg about the camera x axis: its stem (model +Z) points (0, -sin 30, cos 30)
    R, t = rot_x(30.0), np.array([10.0, -20.0, 400.0])
    assert np.allclose(stem.stem_axis(R), [0.0, -0.5, np.sqrt(3) / 2])
    p = stem.stem_point(R, t, [0.0, 0.0, 28.0])
    assert np.allclose(p, [10.0, -20.0 - 14.0, 400.0 + 28.0 * np.sqrt(3) / 2])
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    assert np.allclose(stem.stem_pixel(K, p)[0], [319.5 + 600 * 10 / p[2], 239.5 + 600 * p[1] / p[2]])
    assert np.isnan(stem.stem_pixel(K, [[0.0, 0.0, -5.0]])).all()  # behind the camera
    # a spin about the stem axis does not move the stem; a tilt moves it by the tilt
    assert stem.axis_angle_deg(stem.stem_axis(R @ rot_z(77.0)), stem.stem_axis(R)) == pytest.approx(0.0, abs=1e-6)
    assert stem.axis_angle_deg(stem.stem_axis(R @ rot_x(20.0)), stem.stem_axis(R)) == pytest.approx(20.0)
    flip = stem.stem_axis(R @ rot_x(180.0))
    assert stem.axis_angle_deg(flip, stem.stem_axis(R)) == pytest.approx(180.0)
    assert stem.axis_angle_deg(flip, stem.stem_axis(R), sign_invariant=True) == pytest.approx(0.0, abs=1e-6)
    # batched: (N, 3, 3)
    Rs = np.stack([rot_x(a) for a in (0.0, 45.0, 90.0)])
    assert np.allclose(stem.axis_angle_deg(stem.stem_axis(Rs), [0.0, 0.0, 1.0]), [0.0, 45.0, 90.0])


def test_model_stem_point_is_the_top_of_the_box():
    info = {"min_z": -28.0, "size_z": 56.0, "diameter": 64.0}
    assert np.array_equal(stem.model_stem_point(info), [0.0, 0.0, 28.0])
    assert stem.model_stem_points({"1": info, "2": {"diameter": 5.0}}) == {1: pytest.approx([0.0, 0.0, 28.0])}


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("stem")
    job = write_job(d, "st", scenes=2, views=2, width=160, height=120, scene="single", extra='engine = "raster"\n')
    render_job(job, progress=False)
    return d / "out-st"


def test_dataset_items_carry_the_stem_and_it_sits_on_the_fruit(ds):
    from hwangmod.bop.dataset import load_models

    models = load_models(ds / "models")[1]
    seen = 0
    for size in (None, (80, 60)):
        data = BopDataset(ds, "train_pbr", masks=True, size=size)
        for k in range(len(data)):
            it = data[k]
            for j, o in enumerate(it["obj_ids"]):
                R, t = it["R"][j], it["t"][j]
                assert np.allclose(it["stem_axis"][j], R[:, 2]) and abs(np.linalg.norm(it["stem_axis"][j]) - 1) < 1e-9
                # independent of models_info: the stem point lies on the stem axis through t, as high as the
                # highest model vertex within 3 mm of the +Z axis (within the stem scar's 1.5 mm depth)
                v = models[o].vertices
                top = v[np.hypot(v[:, 0], v[:, 1]) < 3.0][:, 2].max()
                d = it["stem_point"][j] - t
                assert np.linalg.norm(np.cross(d, it["stem_axis"][j])) < 1e-6
                assert 0 <= d @ it["stem_axis"][j] - top < 1.5
                # the stem pixel is on the fruit's amodal silhouette when the stem faces the camera
                u, w = it["stem_px"][j]
                if it["stem_axis"][j][2] < -0.3 and 0 <= u < it["image"].shape[1] and 0 <= w < it["image"].shape[0]:
                    assert it["masks"][j][int(round(w)), int(round(u))]
                    seen += 1
    assert seen >= 1


def test_evaluator_ground_truth_equals_the_dataset_items(ds):
    gt = load_split(ds, "train_pbr")
    data = BopDataset(ds, "train_pbr")
    for k in range(len(data)):
        it = data[k]
        img = gt.images[(it["scene_id"], it["im_id"])]
        for key in ("stem_axis", "stem_point", "stem_px"):
            assert np.allclose(img[key][it["gt_ids"]], it[key]), key
