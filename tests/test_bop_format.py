"""The BOP format core: byte-exact JSON, gt_info, COCO, depth, masks, valid poses, bad input."""

import json

import cv2
import numpy as np
import pytest
from pycocotools import mask as cocomask

from hwangmod.bop import coco, gt_info, images, jsonio, layout, targets, valid_poses
from hwangmod.core.errors import FormatError

# Hand-written expected file: what bop_toolkit's save_json writes for this scene_gt.
EXPECTED_SCENE_GT = (
    "{\n"
    '  "2": [{"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_m2c": [-30.0, 0.0, 600.0], '
    '"obj_id": 1}],\n'
    '  "10": [{"cam_R_m2c": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_m2c": [0.5, 1.0, 250.0], '
    '"obj_id": 2}]\n'
    "}"
)
EXPECTED_SCENE_CAMERA = (
    "{\n"
    '  "0": {"cam_K": [615.0, 0.0, 319.5, 0.0, 615.0, 239.5, 0.0, 0.0, 1.0], "cam_R_w2c": [1.0, 0.0, 0.0, '
    '0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "cam_t_w2c": [0.0, 0.0, 0.0], "depth_scale": 0.1}\n'
    "}"
)
EXPECTED_GT_INFO = (
    "{\n"
    '  "0": [{"bbox_obj": [-3, 1, 5, 2], "bbox_visib": [0, 1, 2, 2], "px_count_all": 18, "px_count_valid": 9, '
    '"px_count_visib": 9, "visib_fract": 0.5}]\n'
    "}"
)


def test_scene_gt_byte_exact_numeric_key_order_and_numpy_types(tmp_path):
    p = tmp_path / "scene_gt.json"
    gt = {
        10: [{"obj_id": np.int64(2), "cam_R_m2c": np.eye(3, dtype=np.float32), "cam_t_m2c": np.float32([0.5, 1, 250])}],
        2: [{"obj_id": 1, "cam_R_m2c": np.eye(3), "cam_t_m2c": np.array([-30.0, 0.0, 600.0])}],
    }
    jsonio.save_scene_gt(p, gt)
    assert p.read_text() == EXPECTED_SCENE_GT
    back = jsonio.load_scene_gt(p)
    assert list(back) == [2, 10]
    assert back[10][0]["cam_R_m2c"].shape == (3, 3) and back[10][0]["cam_t_m2c"].dtype == np.float64


def test_string_keys_sorted_numerically():
    assert jsonio.dumps({"10": 1, "2": 2}) == '{\n  "2": 2,\n  "10": 1\n}'
    assert jsonio.dumps([{"b": 1, "a": 2}, 3]) == '[\n  {"a": 2, "b": 1},\n  3\n]'


def test_scene_camera_byte_exact(tmp_path):
    p = tmp_path / "scene_camera.json"
    K = np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]])
    jsonio.save_scene_camera(p, {0: {"cam_K": K, "depth_scale": 0.1, "cam_R_w2c": np.eye(3), "cam_t_w2c": np.zeros(3)}})
    assert p.read_text() == EXPECTED_SCENE_CAMERA
    cam = jsonio.load_scene_camera(p)
    np.testing.assert_array_equal(cam[0]["cam_K"], K)


def test_gt_info_truncated_object_byte_exact(tmp_path):
    # image 4x3 (w x h) on a canvas padded by 4 px; the object spans x = -3..2, y = 1..5
    h, w, pad = 3, 4, (4, 4)
    large = np.zeros((h + 8, w + 8), bool)
    large[5:7, 1:7] = True  # rows y=1..2, cols x=-3..2: 12 px
    large[7:10, 1:3] = True  # rows y=3..5 (below the image), x=-3..-2: 6 px -> 18 in all
    mask_visib = np.zeros((h, w), bool)
    mask_visib[1:3, 0:3] = True  # 6 px
    depth = np.full((h, w), 500.0)
    depth[1, 2] = 0.0  # one missing depth pixel inside the silhouette
    info = gt_info.calc_gt_info(large, pad, mask_visib, depth)
    in_image = gt_info.crop_to_image(large, pad, (h, w))
    assert info["px_count_all"] == 18 > in_image.sum() == 6
    assert info["px_count_valid"] == 5
    assert info["bbox_obj"] == [-3, 1, 5, 4]  # unclipped, w = max - min, extends below the image
    assert info["bbox_visib"] == [0, 1, 2, 1]
    assert info["visib_fract"] == pytest.approx(6 / 18)
    p = tmp_path / "scene_gt_info.json"
    written = {"bbox_obj": [-3, 1, 5, 2], "bbox_visib": [0, 1, 2, 2], "px_count_all": 18, "px_count_valid": 9,
               "px_count_visib": 9, "visib_fract": 0.5}  # every key of a gt_info entry, written by hand
    assert set(written) == set(info)
    jsonio.save_scene_gt_info(p, {0: [written]})
    assert p.read_text() == EXPECTED_GT_INFO
    assert jsonio.load_scene_gt_info(p)[0][0]["bbox_obj"] == [-3, 1, 5, 2]


def test_gt_info_fully_hidden():
    large = np.zeros((30, 40), bool)
    large[12:15, 15:20] = True
    info = gt_info.calc_gt_info(large, (10, 10), np.zeros((10, 20), bool), np.ones((10, 20)))
    assert info["bbox_obj"] == [-1, -1, -1, -1] and info["bbox_visib"] == [-1, -1, -1, -1]
    assert info["visib_fract"] == 0.0 and info["px_count_all"] == 15 and info["px_count_visib"] == 0


def test_depth_test_visibility_matches_toolkit_rule():
    K = np.array([[100.0, 0, 4.5], [0, 100.0, 4.5], [0, 0, 1]])
    scene = np.full((10, 10), 500.0)
    obj = np.zeros((10, 10))
    obj[2:5, 2:5] = 510.0  # 10 mm behind the surface -> visible with delta 15
    obj[6:8, 6:8] = 600.0  # 100 mm behind -> hidden
    scene[3, 3] = 0.0  # missing scene depth counts as visible
    vis = gt_info.visib_mask_depth_test(scene, obj, K, 15.0)
    assert vis[2:5, 2:5].all() and not vis[6:8, 6:8].any() and vis.sum() == 9


def test_coco_rle_decodes_to_mask_and_bbox_plus_one():
    rng = np.random.default_rng(0)
    m = np.zeros((12, 17), bool)
    m[3:9, 4:11] = True
    m[0, 0] = True  # first pixel set -> leading zero count
    m &= rng.random(m.shape) > 0.2
    m[0, 0] = True
    rle = coco.binary_mask_to_rle(m)
    assert rle["counts"][0] == 0
    enc = cocomask.frPyObjects(rle, *rle["size"])
    np.testing.assert_array_equal(cocomask.decode(enc).astype(bool), m)
    full = np.zeros((12, 17), bool)
    full[3:9, 4:11] = True
    # rows 3..8, columns 4..10: COCO counts both ends (w = 10 - 4 + 1), gt_info does not (w = 10 - 4)
    assert coco.coco_bbox(full) == [4, 3, 7, 6]
    assert gt_info.mask_bbox(np.pad(full, 5), (5, 5)) == [4, 3, 6, 5]
    assert coco.coco_bbox(np.zeros((3, 3), bool)) == [0, 0, 0, 0]
    doc = coco.scene_coco("hwangmod", "train_pbr", [1, 2], [
        {"im_id": 3, "file_name": "rgb/000003.jpg", "width": 17, "height": 12, "instances": [
            {"obj_id": 2, "mask": full, "mask_visib": m, "visib_fract": 0.05},
            {"obj_id": 1, "mask": full, "mask_visib": np.zeros_like(m), "visib_fract": 0.0}]}])
    assert [a["id"] for a in doc["annotations"]] == [1]
    a = doc["annotations"][0]
    assert a["category_id"] == 2 and a["ignore"] is True and a["area"] == int(m.sum())
    json.dumps(doc)  # plain types only


def test_depth_clipped_not_wrapped(tmp_path):
    d = np.array([[70000.0, 500.0], [0.0, 65535.0]])
    with pytest.warns(UserWarning, match="1 depth pixels"):
        n = images.save_depth(tmp_path / "d.png", d, depth_scale=1.0)
    assert n == 1
    raw = images.load_depth_raw(tmp_path / "d.png")
    assert raw.dtype == np.uint16 and raw[0, 0] == 65535 and raw[0, 1] == 500
    np.testing.assert_allclose(images.load_depth(tmp_path / "d.png", 1.0), np.minimum(d, 65535))


def test_depth_scale_roundtrip(tmp_path):
    d = np.array([[1234.5, 6553.4]])
    images.save_depth(tmp_path / "d.png", d, depth_scale=0.1)
    np.testing.assert_allclose(images.load_depth(tmp_path / "d.png", 0.1), d, atol=0.05)


def test_mask_roundtrip_and_bad_masks(tmp_path):
    m = np.eye(5, dtype=bool)
    images.save_mask(tmp_path / "m.png", m)
    np.testing.assert_array_equal(images.load_mask(tmp_path / "m.png"), m)
    import cv2

    cv2.imwrite(str(tmp_path / "m16.png"), (m * 1000).astype(np.uint16))
    with pytest.raises(FormatError, match="m16.png.*8-bit"):
        images.load_mask(tmp_path / "m16.png")
    cv2.imwrite(str(tmp_path / "m7.png"), (m * 7).astype(np.uint8))
    with pytest.raises(FormatError, match="0 or 255"):
        images.load_mask(tmp_path / "m7.png")
    (tmp_path / "trunc.png").write_bytes((tmp_path / "m.png").read_bytes()[:20])
    with pytest.raises(FormatError, match="trunc.png"):
        images.load_mask(tmp_path / "trunc.png")


def test_rgb_has_no_metadata_and_is_deterministic(tmp_path):
    rgb = (np.random.default_rng(1).random((8, 8, 3)) * 255).astype(np.uint8)
    images.save_rgb(tmp_path / "a.jpg", rgb)
    images.save_rgb(tmp_path / "b.jpg", rgb)
    images.save_rgb(tmp_path / "a.png", rgb)
    assert (tmp_path / "a.jpg").read_bytes() == (tmp_path / "b.jpg").read_bytes()
    np.testing.assert_array_equal(images.load_rgb(tmp_path / "a.png"), rgb)
    data = (tmp_path / "a.png").read_bytes()
    assert b"tIME" not in data and b"tEXt" not in data


def test_layout_names():
    assert layout.is_pbr_split("train_pbr") and not layout.is_pbr_split("test") and not layout.is_pbr_split("train_real")
    s = layout.DatasetLayout("/d").scene("train_pbr", 7)
    assert str(s.rgb(3)).endswith("train_pbr/000007/rgb/000003.jpg")
    assert str(s.mask_visib(3, 12)).endswith("mask_visib/000003_000012.png")
    assert str(layout.DatasetLayout("/d").scene("test", 1).rgb(0)).endswith("rgb/000000.png")
    assert layout.model_name(2) == "obj_000002.ply"


def test_valid_poses_roundtrip_and_summary(tmp_path):
    sgt = {0: [{"obj_id": 1}, {"obj_id": 2}], 1: [{"obj_id": 1}], 2: [{"obj_id": 2}, {"obj_id": 2}]}
    info = {0: [{"visib_fract": 0.5}, {"visib_fract": 0.0}], 1: [{"visib_fract": 0.05}],
            2: [{"visib_fract": 0.0}, {"visib_fract": 1.0}]}
    flags = valid_poses.scene_flags(sgt, info, [1, 2])
    assert flags == {0: [1, 0], 1: [1, 0], 2: [0, 1]}
    assert valid_poses.scene_flags(sgt, info, [1, 2], min_visib_fract=0.1)[1] == [0, 0]
    valid_poses.write_valid_poses(tmp_path / "v.txt", flags, [1, 2])
    assert (tmp_path / "v.txt").read_text().splitlines()[0] == "im_id 1:ripe 2:unripe"
    assert valid_poses.read_valid_poses(tmp_path / "v.txt") == ([1, 2], flags)
    summ = valid_poses.split_summary({5: (sgt, info)}, [1, 2])
    assert summ[1]["images"] == [[5, 0], [5, 1]] and summ[2]["hidden_instances"] == 2 and summ[2]["instances"] == 3
    (tmp_path / "bad.txt").write_text("im_id 1:ripe\n0 2\n")
    with pytest.raises(FormatError, match="line 2"):
        valid_poses.read_valid_poses(tmp_path / "bad.txt")


def test_targets():
    sgt = {0: [{"obj_id": 1}, {"obj_id": 1}, {"obj_id": 2}], 1: [{"obj_id": 2}]}
    info = {0: [{"visib_fract": 0.5}, {"visib_fract": 0.1}, {"visib_fract": 0.09}], 1: [{"visib_fract": 0.0}]}
    assert targets.targets_bop19({3: (sgt, info)}) == [{"im_id": 0, "inst_count": 2, "obj_id": 1, "scene_id": 3}]
    assert targets.targets_bop24({3: (sgt, info)}) == [{"im_id": 0, "scene_id": 3}]


@pytest.mark.parametrize(
    "text, match",
    [
        ('{\n  "0": [{"cam_R_m2c": [1, 0, 0', "not valid JSON"),
        ("hello", "not valid JSON"),
        ('{"0": [{"cam_t_m2c": [0, 0, 1], "obj_id": 1}]}', "missing key 'cam_R_m2c'"),
        ('{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0], "obj_id": 1}]}', "3 numbers"),
        ('{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 1], "obj_id": "a"}]}', "integer"),
        ('{"0": [{"cam_R_m2c": [2, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 1], "obj_id": 1}]}', "not a rotation"),
        ('{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, -1], "cam_t_m2c": [0, 0, 1], "obj_id": 1}]}', "not a rotation"),
        ('{"x": []}', "not an integer"),
    ],
)
def test_scene_gt_bad_input_names_file(tmp_path, text, match):
    p = tmp_path / "scene_gt.json"
    p.write_text(text)
    with pytest.raises(FormatError, match=match) as ei:
        jsonio.load_scene_gt(p)
    assert "scene_gt.json" in str(ei.value)


def test_other_loaders_bad_input(tmp_path):
    p = tmp_path / "camera.json"
    p.write_text('{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 640}')
    with pytest.raises(FormatError, match="camera.json.*height"):
        jsonio.load_camera(p)
    p = tmp_path / "scene_camera.json"
    p.write_text('{"0": {"cam_K": [1, 2, 3]}}')
    with pytest.raises(FormatError, match=r"scene_camera.json \[0.cam_K\]"):
        jsonio.load_scene_camera(p)
    p = tmp_path / "scene_gt_info.json"
    p.write_text('{"0": [{"bbox_obj": [1, 2, 3], "bbox_visib": [1, 2, 3, 4]}]}')
    with pytest.raises(FormatError, match="bbox_obj"):
        jsonio.load_scene_gt_info(p)
    p = tmp_path / "models_info.json"
    p.write_text('{"1": {"diameter": 70}}')
    with pytest.raises(FormatError, match="min_x"):
        jsonio.load_models_info(p)
    with pytest.raises(FormatError, match="file not found"):
        jsonio.load_json(tmp_path / "nope.json")


def test_models_info_symmetries_roundtrip(tmp_path):
    info = {1: {"diameter": 70.0, "min_x": -35.0, "min_y": -35.0, "min_z": -30.0, "size_x": 70.0, "size_y": 70.0,
                "size_z": 60.0, "symmetries_continuous": [{"axis": np.array([0, 0, 1.0]), "offset": np.zeros(3)}],
                "symmetries_discrete": [np.diag([1.0, -1, -1, 1])]}}
    p = tmp_path / "models_info.json"
    jsonio.save_models_info(p, info)
    text = p.read_text()
    assert '"symmetries_continuous": [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]' in text
    back = jsonio.load_models_info(p)
    np.testing.assert_array_equal(back[1]["symmetries_discrete"][0], np.diag([1.0, -1, -1, 1]))


def test_own_png_encoder_decodes_with_opencv_and_imageio():
    import imageio.v3 as iio

    from hwangmod.bop.images import encode_png_gray

    rng = np.random.default_rng(1)
    for dt in (np.uint8, np.uint16):
        for shape in ((1, 1), (3, 5), (97, 131)):
            a = rng.integers(0, np.iinfo(dt).max + 1, shape).astype(dt)
            data = encode_png_gray(a)
            b = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            assert b.dtype == dt and np.array_equal(a, b)
            assert np.array_equal(iio.imread(data, extension=".png"), a)


def test_rle_matches_full_scan_and_pycocotools_on_random_masks():
    rng = np.random.default_rng(0)
    for _ in range(500):
        H, W = (int(x) for x in rng.integers(1, 9, 2))
        m = rng.random((H, W)) < rng.random()
        if rng.random() < 0.4:
            m[:, : rng.integers(0, W + 1)] = False
        if rng.random() < 0.4:
            m[:, rng.integers(0, W + 1):] = False
        rle = coco.binary_mask_to_rle(m)
        assert rle["counts"] == _runs_brute_force(m) and rle["size"] == [H, W]
        assert np.array_equal(cocomask.decode(cocomask.frPyObjects(rle, H, W)).astype(bool), m)


def _runs_brute_force(m):
    """COCO's uncompressed RLE by its definition: walk the pixels column by column, count alternating runs
    of 0s and 1s, the first run counting 0s (so it is 0 long when the first pixel is set)."""
    counts, value, run = [], False, 0
    for x in range(m.shape[1]):
        for y in range(m.shape[0]):
            if bool(m[y, x]) != value:
                counts.append(run)
                value, run = not value, 0
            run += 1
    return counts + [run] if run or counts else counts


def test_rle_brute_force_reference():
    assert _runs_brute_force(np.array([[0, 1], [1, 1]], bool)) == [1, 3]
    assert _runs_brute_force(np.array([[1, 0], [0, 0]], bool)) == [0, 1, 3]
    assert _runs_brute_force(np.zeros((2, 3), bool)) == [6]
