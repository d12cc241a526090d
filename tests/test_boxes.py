"""The bottom layer: boxes.py (projected box, mask box, IoU), atomic.py, bop/dataset.py loaders.

Expected values are hand-computed or come from a second method (brute force, pycocotools, shapely-free
rectangle algebra written out below)."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest
from pycocotools import mask as cocomask

from hwangmod.bop import dataset, jsonio
from hwangmod.bop.layout import DatasetLayout
from hwangmod.core import boxes
from hwangmod.core.atomic import atomic_path, copy_atomic, temp_path, write_bytes_atomic
from hwangmod.core.errors import FormatError, HwangmodError
from hwangmod.core.geometry import intrinsics, project, project_cam

K = intrinsics(500.0, 400.0, 320.0, 240.0)


def test_project_cam_matches_pinhole_by_hand():
    uv, z = project_cam(K, np.array([[0.0, 0.0, 1000.0], [100.0, -50.0, 500.0]]))
    np.testing.assert_allclose(uv, [[320.0, 240.0], [320.0 + 500 * 0.2, 240.0 - 400 * 0.1]])
    np.testing.assert_allclose(z, [1000.0, 500.0])


def test_projected_box_spans_point_centres_and_drops_points_behind():
    pts = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 0.0], [0.0, 0.0, -2000.0]])  # last one ends up behind
    b = boxes.projected_box(K, np.eye(3), [0.0, 0.0, 1000.0], pts)
    # x: 320 .. 320 + 500*100/1000 = 370; y: 240 .. 240 + 400*50/1000 = 260 (no +1, behind point dropped)
    np.testing.assert_allclose(b, [320.0, 240.0, 370.0, 260.0])
    assert boxes.projected_box(K, np.eye(3), [0.0, 0.0, -10.0], pts[:2]) is None


def test_projected_box_equals_brute_force_over_random_poses():
    rng = np.random.default_rng(3)
    pts = rng.normal(0, 30, (200, 3))
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        t = rng.uniform([-100, -100, 300], [100, 100, 900])
        P = pts @ R.T + t
        u = 500.0 * P[:, 0] / P[:, 2] + 320.0
        v = 400.0 * P[:, 1] / P[:, 2] + 240.0
        np.testing.assert_allclose(boxes.projected_box(K, R, t, pts), [u.min(), v.min(), u.max(), v.max()])
        uv, _ = project(K, R, t, pts)
        np.testing.assert_allclose(uv, np.stack([u, v], 1))


def test_mask_bbox_and_file_conventions_against_pycocotools():
    m = np.zeros((30, 40), bool)
    m[5:9, 10:21] = True  # rows 5..8, cols 10..20
    m[20, 3] = True
    assert boxes.mask_bbox(m) == (3, 5, 20, 20)
    assert boxes.mask_bbox(m, offset=(2, 1)) == (1, 4, 18, 19)
    assert boxes.mask_bbox(np.zeros((4, 4), bool)) is None
    assert boxes.to_bop_xywh((3, 5, 20, 20)) == [3, 5, 17, 15]
    rle = cocomask.encode(np.asfortranarray(m.astype(np.uint8)))
    assert boxes.to_coco_xywh(boxes.mask_bbox(m)) == cocomask.toBbox(rle).astype(int).tolist()


def _iou_by_hand(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def test_iou_matrix_known_values_and_loop():
    a = np.array([[0, 0, 10, 10], [5, 5, 15, 15], [20, 20, 20, 30]], float)  # last: zero area
    b = np.array([[0, 0, 10, 10], [10, 0, 20, 10], [20, 20, 20, 30]], float)
    M = boxes.iou_matrix(a, b)
    assert M[0, 0] == 1.0 and M[0, 1] == 0.0
    assert M[1, 0] == pytest.approx(25 / 175)
    assert M[2, 2] == 0.0  # empty union gives 0, not NaN
    assert np.isnan(boxes.iou_matrix([[np.nan] * 4], b)).all()
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 50, (30, 2))
    c = np.hstack([x, x + rng.uniform(1, 30, (30, 2))])
    ref = np.array([[_iou_by_hand(p, q) for q in c] for p in c])
    np.testing.assert_allclose(boxes.iou_matrix(c, c), ref, atol=1e-12)
    assert boxes.iou(c[0], c[1]) == pytest.approx(ref[0, 1])


def test_atomic_write_never_leaves_partial_file(tmp_path):
    p = tmp_path / "sub" / "f.bin"
    write_bytes_atomic(p, b"abc")
    assert p.read_bytes() == b"abc"
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer died")
    assert p.read_bytes() == b"abc" and not temp_path(p).exists()
    copy_atomic(p, tmp_path / "g.bin")
    assert (tmp_path / "g.bin").read_bytes() == b"abc"
    assert str(mp.current_process().pid) in temp_path(p).name  # two processes never share a temp file


def _writer(args):
    path, k = args
    for _ in range(50):
        write_bytes_atomic(path, bytes([k]) * 100_000)
    return k


def test_concurrent_writers_of_one_file_never_collide(tmp_path):
    p = tmp_path / "shared.bin"
    with mp.get_context("spawn").Pool(2) as pool:
        assert sorted(pool.map(_writer, [(p, 1), (p, 2)])) == [1, 2]
    data = p.read_bytes()
    assert len(data) == 100_000 and len(set(data)) == 1  # one writer's whole content, never a mix
    assert [q.name for q in tmp_path.iterdir()] == ["shared.bin"]


def _dataset(tmp_path):
    from hwangmod.bop.ply import MeshData, write_bop_ply

    root = tmp_path / "ds"
    dl = DatasetLayout(root)
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], float)
    write_bop_ply(dl.model(1), MeshData(v, np.array([[0, 1, 2]])))
    info = {"diameter": 14.142, "min_x": 0, "min_y": 0, "min_z": 0, "size_x": 10, "size_y": 10, "size_z": 0}
    jsonio.save_models_info(dl.models_info(), {1: info})
    jsonio.save_camera(dl.camera, 64, 48, K, 0.1)
    return dl


def test_load_models_and_bad_input(tmp_path):
    dl = _dataset(tmp_path)
    info, meshes = dataset.load_models(dl.models_dir())
    assert list(info) == [1] and meshes[1].faces.tolist() == [[0, 1, 2]]
    with pytest.raises(FormatError, match="obj_id 2 is not in"):
        dataset.load_models(dl.models_dir(), obj_ids=[2])
    with pytest.raises(FormatError, match="is missing"):
        dataset.load_models(tmp_path / "nowhere")
    assert dataset.model_obj_ids(dl) == [1]
    assert dataset.eval_models_dir(dl) == dl.models_dir()


def test_require_same_models_names_the_differing_file(tmp_path):
    a = _dataset(tmp_path / "a")
    b = _dataset(tmp_path / "b")
    dataset.require_same_models([a.root, b.root])
    jsonio.save_camera(b.camera, 64, 48, intrinsics(501.0, 400.0, 320.0, 240.0), 0.1)
    dataset.require_same_models([a.root, b.root], camera=False)  # only models compared
    with pytest.raises(HwangmodError, match="camera.json differs"):
        dataset.require_same_models([a.root, b.root])


def test_scene_tracks_roundtrip_and_bad_file(tmp_path):
    sl = DatasetLayout(tmp_path).scene("train_seq", 0)
    assert dataset.load_scene_tracks(sl) is None
    dataset.save_scene_tracks(sl, "row", {2: [], 0: [], 1: []}, [1, 2])
    t = dataset.load_scene_tracks(sl)
    assert t == {"trajectory": "row", "frames": [0, 1, 2], "tracks": {0: 1, 1: 2}, "obj_ids": {0: 1, 1: 2}}
    sl.scene_tracks.write_text("[1, 2]")
    with pytest.raises(FormatError):
        dataset.load_scene_tracks(sl)


def test_writer_omits_world_pose_of_an_image_without_one(tmp_path):
    """A View with R_w2c = None (a real image) gets no cam_R_w2c/cam_t_w2c keys, and the file loads back."""
    from hwangmod.bop.writer import View, write_scene

    d = np.full((12, 16), 500.0)
    write_scene(tmp_path / "000000", "train", "t", K, 0.1, [View(np.zeros((12, 16, 3), np.uint8), d, [])], [1])
    text = (tmp_path / "000000" / "scene_camera.json").read_text()
    assert "w2c" not in text and "null" not in text
    cams = jsonio.load_scene_camera(tmp_path / "000000" / "scene_camera.json")
    assert set(cams[0]) == {"cam_K", "depth_scale"}
