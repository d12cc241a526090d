"""Training targets beyond the centre cell (the neighbour cells of encode(), the crop window) and decoding, checked
against the projected geometry computed here by hand (pinhole, pixel centres), not by the code under test."""

import numpy as np
import pytest

pytest.importorskip("torch")

from hwangmod.core.errors import HwangmodError  # noqa: E402
from hwangmod.pose.model import STRIDE  # noqa: E402
from hwangmod.pose.train import ModelPoints, check_crop, crop_window, encode  # noqa: E402

K = np.array([[150.0, 0, 79.5], [0, 150.0, 63.5], [0, 0, 1]])
BALL = np.random.default_rng(0).normal(size=(400, 3))
BALL = 30.0 * BALL / np.linalg.norm(BALL, axis=1, keepdims=True)  # a 60 mm sphere's surface (mm)
MP = ModelPoints({1: BALL, 2: BALL}, {1: 60.0, 2: 60.0}, {1: True, 2: True})


def _by_hand(t):
    """Projected centre and box [x1, y1, x2, y2] of the sphere points at t (camera frame, mm)."""
    P = BALL + t
    uv = P[:, :2] / P[:, 2:3] * 150.0 + K[:2, 2]
    c = t[:2] / t[2] * 150.0 + K[:2, 2]
    return c, [uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]


def _item(ts, objs=None):
    n = len(ts)
    return {"K": K, "obj_ids": objs or [1] * n, "R": [np.eye(3)] * n, "t": [np.asarray(t, float) for t in ts],
            "visib_fract": [0.9] * n}


def test_neighbour_cells_decode_the_same_centre_and_box():
    t = np.array([-10.0, 5.0, 300.0])  # a ~30 px fruit: its box covers several 8 px cells
    (u, v), box = _by_hand(t)
    enc = encode(_item([t]), 160, 128, MP, 2, reach=1)
    cells = {e["cell"] for e in enc["inst"]}
    j0, i0 = int(v // STRIDE), int(u // STRIDE)
    want = {(j, i) for j in range(j0 - 1, j0 + 2) for i in range(i0 - 1, i0 + 2)
            if box[0] <= (i + 0.5) * STRIDE <= box[2] and box[1] <= (j + 0.5) * STRIDE <= box[3]} | {(j0, i0)}
    assert cells == want and len(want) == 9
    assert [e["centre"] for e in enc["inst"]].count(True) == 1
    for e in enc["inst"]:
        j, i = e["cell"]
        assert np.allclose([(i + 0.5 + e["off"][0]) * STRIDE, (j + 0.5 + e["off"][1]) * STRIDE], [u, v], atol=1e-9)
        cx, cy = (i + 0.5) * STRIDE, (j + 0.5) * STRIDE
        d = np.exp(e["box"]) * STRIDE
        assert np.allclose([cx - d[0], cy - d[1], cx + d[2], cy + d[3]], box, atol=1e-9)
    assert np.count_nonzero(enc["hm"] == 1.0) == 1  # the heatmap keeps its single peak
    assert [e["cell"] for e in encode(_item([t]), 160, 128, MP, 2, reach=0)["inst"]] == [(j0, i0)]


def test_a_shared_neighbour_goes_to_the_nearer_fruit_and_centres_stay_their_own():
    # two fruit two cells apart along x: the cell between them is a neighbour of both
    z = 300.0
    ta = np.array([(4.5 * STRIDE - 79.5) / 150 * z, (7.5 * STRIDE - 63.5) / 150 * z, z])  # centre of cell (7, 4)
    tb = np.array([(6.9 * STRIDE - 79.5) / 150 * z, (7.5 * STRIDE - 63.5) / 150 * z, z])  # inside cell (7, 6), off 0.4
    enc = encode(_item([ta, tb], [1, 2]), 160, 128, MP, 2, reach=1)
    owner = {}
    for e in enc["inst"]:
        assert e["cell"] not in owner  # one target per cell
        owner[e["cell"]] = e["obj"]
    assert owner[(7, 4)] == 1 and owner[(7, 6)] == 2
    assert owner[(7, 5)] == 1  # 8 px from a's centre, 11.2 px from b's


def test_crop_window_moves_the_principal_point_and_slices_the_pixels():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (128, 160, 3), np.uint8)
    depth = rng.uniform(200, 900, (128, 160)).astype(np.float32)
    t = np.array([20.0, -15.0, 400.0])
    it, d = crop_window({**_item([t]), "image": img}, depth, (96, 64), np.random.default_rng(7))
    # where the window lies, found from the pixels themselves
    hits = [(y, x) for y in range(128 - 64 + 1) for x in range(160 - 96 + 1) if np.array_equal(img[y:y + 64, x:x + 96], it["image"])]
    (y0, x0), = hits
    assert np.array_equal(d, depth[y0:y0 + 64, x0:x0 + 96])
    (u, v), _ = _by_hand(t)
    uc, vc = (it["K"] @ t)[:2] / t[2]
    assert np.allclose([uc, vc], [u - x0, v - y0], atol=1e-9)
    assert np.array_equal(K, np.array([[150.0, 0, 79.5], [0, 150.0, 63.5], [0, 0, 1]]))  # the caller's K untouched


@pytest.mark.parametrize("crop", ["160x100", "abc", (192, 64), (0, 64)])
def test_bad_crop_is_one_line_naming_the_option(crop):
    with pytest.raises(HwangmodError, match="--crop"):
        check_crop(crop, (160, 128))


def test_good_crop_parses():
    assert check_crop("96x64", (160, 128)) == (96, 64) and check_crop(None, (160, 128)) is None


def test_decode_one_class_per_cell_neighbours_of_other_classes_kept():
    import torch

    from hwangmod.pose.predict import decode

    logit = lambda p: float(np.log(p / (1 - p)))  # noqa: E731
    cls = torch.full((1, 2, 16, 20), logit(0.01))
    cls[0, 0, 5, 5], cls[0, 1, 5, 5] = logit(0.6), logit(0.7)  # one fruit, both classes hot: the hotter one
    cls[0, 0, 9, 9], cls[0, 1, 9, 10] = logit(0.8), logit(0.5)  # two fruit side by side, one of each class
    out = {"cls": cls, "box": torch.zeros(1, 4, 16, 20), "trans": torch.zeros(1, 3, 16, 20), "rot": torch.zeros(1, 3, 16, 20)}
    dets = decode(out, K, min_score=0.3)
    got = sorted((o, round(s, 6)) for o, s, *_ in dets)
    assert got == [(1, 0.8), (2, 0.5), (2, 0.7)]


def test_a_window_always_holds_a_fruit_centre_when_there_is_one():
    img = np.zeros((128, 160, 3), np.uint8)
    t = np.array([-120.0, -100.0, 400.0])  # near the top-left corner: most windows would miss it
    (u, v), _ = _by_hand(t)
    assert u < 60 and v < 40
    corners = set()
    for seed in range(60):
        it, _ = crop_window({**_item([t]), "image": img}, None, (64, 64), np.random.default_rng(seed))
        uc, vc = (it["K"] @ t)[:2] / t[2]
        assert 0 <= uc < 64 and 0 <= vc < 64
        corners.add((round(K[0, 2] - it["K"][0, 2]), round(K[1, 2] - it["K"][1, 2])))
    assert len(corners) > 10  # still random windows, not one fixed placement
    hidden = {**_item([t]), "image": img, "visib_fract": [0.05]}  # no fruit to hold: any window
    it, _ = crop_window(hidden, None, (64, 64), np.random.default_rng(1))
    assert it["image"].shape == (64, 64, 3)
