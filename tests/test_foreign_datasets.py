"""validate, stats, export, eval and BopDataset on BOP datasets that hwangmod did not write (issue 27):
a BlenderProc ``write_bop`` output and an LM-O-shaped test split, both written here by
tests/foreign_fixtures.py in their tools' conventions. No false errors; notes say what was skipped; every
check that does not need a missing file still runs and still catches a corruption; hwangmod's own exact
rules still hold where a dataset carries hwangmod's stamp."""

import json
import shutil

import numpy as np
import pytest
import yaml
from foreign_fixtures import blenderproc_dataset, lmo_dataset

from hwangmod.bop import jsonio, rotations
from hwangmod.bop.provenance import dataset_by_hwangmod
from hwangmod.cli import main
from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import rot_about
from hwangmod.data import BopDataset
from hwangmod.evaluate.results import save_results
from hwangmod.stats import dataset_stats
from hwangmod.validate import validate_dataset


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    d = tmp_path_factory.mktemp("foreign")
    return blenderproc_dataset(d / "bp"), lmo_dataset(d / "lmo")


@pytest.fixture
def bp(fixtures, tmp_path):
    return shutil.copytree(fixtures[0], tmp_path / "bp")


@pytest.fixture
def lmo(fixtures, tmp_path):
    return shutil.copytree(fixtures[1], tmp_path / "lmo")


def _lines(capsys, *argv):
    rc = main(list(argv))
    return rc, capsys.readouterr().out.strip().splitlines()


def _edit(path, fn):
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


# ---------------------------------------------------------------- the fixtures are what they claim


def test_fixtures_have_the_peers_shapes(fixtures):
    bp, lmo = fixtures
    assert not dataset_by_hwangmod(bp) and not dataset_by_hwangmod(lmo)
    chunk = bp / "train_pbr" / "000000"
    cams = jsonio.load_scene_camera(chunk / "scene_camera.json")
    gts = jsonio.load_scene_gt(chunk / "scene_gt.json")
    # two physical scenes in one chunk: object 2's world pose differs between image 0 and image 2
    t0, t2 = (cams[i]["cam_R_w2c"].T @ (gts[i][1]["cam_t_m2c"] - cams[i]["cam_t_w2c"]) for i in (0, 2))
    assert np.linalg.norm(t0 - t2) > 10
    assert "cam_R_w2c" not in jsonio.load_scene_camera(bp / "train_pbr/000001/scene_camera.json")[0]
    import cv2

    shared = 0
    for im in range(4):
        a, b = (cv2.imread(str(chunk / "mask_visib" / f"{im:06d}_{g:06d}.png"), 0) > 0 for g in (0, 1))
        shared += int(np.count_nonzero(a & b))
    assert 1 <= shared <= 20  # a few edge pixels, as the toolkit's depth test gives touching objects
    assert not (lmo / "test/000002/depth").exists() and not (lmo / "test/000002/mask").exists()
    devs = [rotations.deviation(g["cam_R_m2c"]) for lst in jsonio.load_scene_gt(
        lmo / "test/000002/scene_gt.json", check_rotation=False).values() for g in lst]
    assert max(devs) > 1e-2 and sum(d > 1e-4 for d in devs) >= 3


# ---------------------------------------------------------------- validate


def test_blenderproc_chunk_validates_with_notes(fixtures, capsys):
    rc, lines = _lines(capsys, "validate", str(fixtures[0]), "--workers", "1")
    assert rc == 0, lines
    assert not any(line.startswith(("error", "warning")) for line in lines), lines
    notes = "\n".join(line for line in lines if line.startswith("note"))
    assert "chunks of several physical scenes" in notes
    assert "visible for two instances" in notes and "depth test" in notes
    assert "valid_poses" in notes and "models_eval/ is absent" in notes
    rep = validate_dataset(fixtures[0])
    assert rep.errors == 0 and rep.images_checked == 6 and rep.instances_checked == 18 and rep.images_decoded == 6


def test_blenderproc_with_hwangmods_stamp_gets_the_exact_rules(bp):
    for chunk in ("000000", "000001"):
        (bp / "train_pbr" / chunk / "scene_spec.json").write_text("{}")
    assert dataset_by_hwangmod(bp)
    msgs = [f.message for f in validate_dataset(bp).findings if f.severity == "error"]
    assert any("moves" in m for m in msgs)  # one scene folder = one static world
    assert any("visible pixels are also visible in" in m for m in msgs)  # no pixel visible twice


def test_an_object_moving_within_a_physical_scene_is_still_an_error(bp):
    p = bp / "train_pbr/000000/scene_gt.json"
    gt = jsonio.load_json(p)
    R = np.reshape(gt["1"][0]["cam_R_m2c"], (3, 3)) @ rot_about([0, 0, 1], np.radians(360 / 28 * 3))
    gt["1"][0]["cam_R_m2c"] = R.ravel().tolist()  # the sphere turns about its axis: same silhouette
    jsonio.save_json(p, gt)
    rep = validate_dataset(bp)
    assert [f.message for f in rep.findings if f.severity == "error"] == [
        next(f.message for f in rep.findings if "moves" in f.message)]
    assert "image 1: gt 0 moves" in next(f.message for f in rep.findings if f.severity == "error")


def test_a_large_shared_visible_region_is_an_error_everywhere(bp):
    import cv2

    d = bp / "train_pbr/000000/mask_visib"
    a = cv2.imread(str(d / "000000_000000.png"), 0)
    cv2.imwrite(str(d / "000000_000002.png"), a)  # the box's visible mask replaced by sphere 1's
    msgs = [f.message for f in validate_dataset(bp).findings if f.severity == "error"]
    assert any("also visible in" in m and "depth-test delta" in m for m in msgs), msgs


def test_lmo_validates_with_notes_and_checks_what_it_can(fixtures, capsys):
    rc, lines = _lines(capsys, "validate", str(fixtures[1]))
    assert rc == 0, lines
    text = "\n".join(lines)
    assert "depth/ is absent" in text and "mask/ or mask_visib/ is absent" in text
    assert "scene_gt_coco.json is absent" in text
    devs = [rotations.deviation(g["cam_R_m2c"]) for lst in jsonio.load_scene_gt(
        fixtures[1] / "test/000002/scene_gt.json", check_rotation=False).values() for g in lst]
    n_near = sum(d > rotations.STRICT_TOL for d in devs)
    warn = [line for line in lines if line.startswith("warning") and "cam_R_m2c" in line]
    assert len(warn) == 1 and f"{n_near} of {len(devs)} cam_R_m2c" in warn[0] and f"{max(devs):.3g}" in warn[0]
    assert any(line.startswith("warning") and "models_eval/models_info.json" in line for line in lines)
    rep = validate_dataset(fixtures[1])
    assert rep.images_checked == 4 and rep.images_decoded == 4 and rep.instances_checked == 20


@pytest.mark.parametrize("key,change,message", [
    ("bbox_obj", lambda v: [v[0] + 5, v[1], v[2], v[3]], "bbox_obj"),
    ("px_count_all", lambda v: int(v * 1.6), "px_count_all is"),
    ("visib_fract", lambda v: v / 2, "visib_fract is"),
])
def test_lmo_gt_info_is_checked_without_masks(lmo, key, change, message):
    p = lmo / "test/000002/scene_gt_info.json"
    info = jsonio.load_json(p)
    first = next(k for k, lst in info.items() if lst[0]["px_count_visib"] > 0)
    info[first][0][key] = change(info[first][0][key])
    jsonio.save_json(p, info)
    errs = [f for f in validate_dataset(lmo).findings if f.severity == "error"]
    assert errs and all(f.file == "test/000002/scene_gt_info.json" for f in errs)
    assert any(f"image {first} gt 0: {message}" in f.message for f in errs), errs


def test_lmo_scaled_rotation_and_targets_still_errors(lmo):
    p = lmo / "test/000002/scene_gt.json"
    gt = jsonio.load_json(p)
    k = next(iter(gt))
    gt[k][1]["cam_R_m2c"] = (np.reshape(gt[k][1]["cam_R_m2c"], (3, 3)) * 1.1).ravel().tolist()
    jsonio.save_json(p, gt)
    _edit(lmo / "test_targets_bop19.json", lambda t: t[0].update(inst_count=t[0]["inst_count"] + 1))
    msgs = [f.message for f in validate_dataset(lmo).findings if f.severity == "error"]
    assert any(f"image {k} gt 1: cam_R_m2c is not a rotation" in m for m in msgs)
    assert any("inst_count" in m for m in msgs)


def test_a_broken_file_is_listed_once(bp):
    m = bp / "train_pbr/000000/mask_visib/000001_000000.png"
    m.write_bytes(m.read_bytes()[:-30])
    j = bp / "train_pbr/000000/rgb/000002.jpg"
    j.write_bytes(j.read_bytes()[:-40])
    rep = validate_dataset(bp, deep=True)
    for f in (m, j):
        rel = str(f.relative_to(bp))
        hits = [x for x in rep.findings if x.file == rel]
        assert len(hits) == 1 and hits[0].severity == "error", hits
    assert "full decode" in next(x.message for x in rep.findings if x.file.endswith("000001_000000.png"))


# ---------------------------------------------------------------- stats, export, eval, BopDataset


def test_stats_name_foreign_objects(fixtures, capsys):
    for root, split, ids in ((fixtures[0], "train_pbr", [1, 2, 3]), (fixtures[1], "test", None)):
        st = dataset_stats(root)[split]
        names = set(st["classes"])
        assert "ripe" not in names and "unripe" not in names
        assert all(n.startswith("obj_") for n in names)
        if ids:
            assert sorted(names) == [f"obj_{o:06d}" for o in ids]
            assert sum(c["instances"] for c in st["classes"].values()) == 18
    rc, lines = _lines(capsys, "stats", str(fixtures[1]))
    assert rc == 0 and not any("ripe" in line for line in lines)


def test_export_coco_and_yolo_give_every_obj_id_a_class(fixtures, tmp_path, capsys):
    bp = fixtures[0]
    assert main(["export", "coco", str(bp), str(tmp_path / "coco")]) == 0
    doc = json.loads((tmp_path / "coco/annotations/instances_train_pbr.json").read_text())
    assert [(c["id"], c["name"]) for c in doc["categories"]] == [(o, f"obj_{o:06d}") for o in (1, 2, 3)]
    assert {a["category_id"] for a in doc["annotations"]} == {1, 2, 3}
    assert all(a["category_id"] == a["obj_id"] for a in doc["annotations"])
    assert main(["export", "yolo", str(bp), str(tmp_path / "yolo"), "--val", "0"]) == 0
    y = yaml.safe_load((tmp_path / "yolo/data.yaml").read_text())
    assert y["nc"] == 3 and y["names"] == {0: "obj_000001", 1: "obj_000002", 2: "obj_000003"}
    cls = {int(line.split()[0]) for p in (tmp_path / "yolo/labels/train").glob("*.txt") for line in p.read_text().splitlines()}
    assert cls == {0, 1, 2}


def test_classes_json_naming_some_obj_ids(bp, tmp_path):
    (bp / "classes.json").write_text('{"1": "ripe", "2": "unripe"}')
    rep = validate_dataset(bp)
    assert rep.errors == 0
    assert any(f.file == "classes.json" and f.severity == "warning" and "obj_ids 3" in f.message for f in rep.findings)
    assert main(["export", "coco", str(bp), str(tmp_path / "coco")]) == 0
    doc = json.loads((tmp_path / "coco/annotations/instances_train_pbr.json").read_text())
    assert [c["name"] for c in doc["categories"]] == ["ripe", "unripe", "obj_000003"]
    assert {a["obj_id"]: a["category_id"] for a in doc["annotations"]} == {1: 1, 2: 2, 3: 3}
    assert set(dataset_stats(bp)["train_pbr"]["classes"]) == {"ripe", "unripe", "obj_000003"}


def test_export_yolo_of_lmo_uses_nearest_rotations(fixtures, tmp_path, capsys):
    assert main(["export", "yolo", str(fixtures[1]), str(tmp_path / "y"), "--val", "0"]) == 0
    err = capsys.readouterr().err
    assert "replaced by their nearest rotation (off a rotation by up to" in err
    assert len(list((tmp_path / "y/labels/train").glob("*.txt"))) == 4
    with pytest.raises(HwangmodError, match="needs the dataset's masks"):
        from hwangmod.export.yolo import export_yolo

        export_yolo(fixtures[1], tmp_path / "s", task="segment")


def test_export_coco_without_masks_gives_boxes_from_gt_info(fixtures, tmp_path, capsys):
    lmo = fixtures[1]
    assert main(["export", "coco", str(lmo), str(tmp_path / "c")]) == 0
    err = capsys.readouterr().err
    assert "the dataset has no masks (1 scenes): annotations carry boxes from scene_gt_info" in err
    doc = json.loads((tmp_path / "c/annotations/instances_test.json").read_text())
    infos = jsonio.load_scene_gt_info(lmo / "test/000002/scene_gt_info.json")
    want = {(im["im_id"], g): gi for im in doc["images"] for g, gi in enumerate(infos[im["im_id"]])
            if gi["px_count_visib"] > 0}
    anns = {(next(i["im_id"] for i in doc["images"] if i["id"] == a["image_id"]), a["gt_id"]): a
            for a in doc["annotations"]}
    assert anns.keys() == want.keys() and len(anns) > 10
    for k, a in anns.items():
        x, y, w, h = want[k]["bbox_visib"]  # BOP w = x2 - x1; COCO's is one more
        assert a["bbox"] == [x, y, w + 1, h + 1] and a["area"] == want[k]["px_count_visib"]
        assert "segmentation" not in a
    with pytest.raises(HwangmodError, match="no mask/ folder: this export needs the dataset's masks"):
        from hwangmod.export.coco import export_coco

        export_coco(lmo, tmp_path / "c2", amodal=True)


def test_eval_poses_of_lmo_ground_truth_is_perfect(fixtures, tmp_path, capsys):
    lmo = fixtures[1]
    gts = jsonio.load_scene_gt(lmo / "test/000002/scene_gt.json", check_rotation=False)
    rows = [{"scene_id": 2, "im_id": im, "obj_id": g["obj_id"], "score": 1.0, "R": g["cam_R_m2c"],
             "t": g["cam_t_m2c"], "time": 0.01} for im, lst in gts.items() for g in lst]
    save_results(tmp_path / "gt_lmo-test.csv", rows)
    rc, lines = _lines(capsys, "eval", "poses", str(tmp_path / "gt_lmo-test.csv"), "--dataset", str(lmo),
                       "--split", "test", "--json")
    assert rc == 0
    rep = json.loads("\n".join(lines))
    assert rep["bop19"]["AR_MSSD"] == 1.0 and rep["bop19"]["AR_MSPD"] == 1.0 and "AR_VSD" not in rep["bop19"]
    assert any("nearest rotation" in n for n in rep["notes"]) and any("VSD skipped" in n for n in rep["notes"])
    assert "ripe" not in rep["accuracy"] and all(k.startswith("obj_") or k == "mean" for k in rep["accuracy"])
    assert rep["accuracy"]["mean"]["ADD"] == 100.0


def test_bopdataset_reads_foreign_datasets(fixtures):
    bp, lmo = fixtures
    ds = BopDataset(lmo, "test")
    assert len(ds) == 4
    for k in range(len(ds)):
        for R in ds[k]["R"]:
            assert rotations.deviation(R) < 1e-9
    with pytest.raises(HwangmodError, match="masks=True"):
        BopDataset(lmo, "test", masks=True)
    item = BopDataset(bp, "train_pbr", masks=True, depth="exact")[0]
    assert item["masks_visib"].shape == (3, 120, 160) and item["depth"].shape == (120, 160)
    assert list(item["obj_ids"]) == [1, 2, 3]


def test_near_rotation_rules():
    R = rot_about([1, 2, 3], 0.7)
    assert rotations.orthonormalise(R)[0] is R  # exact rotations are kept bit for bit
    rounded = np.round(R, 4)
    fixed, dev = rotations.orthonormalise(rounded)
    assert 1e-6 < dev < 1e-3 and rotations.deviation(fixed) < 1e-12
    assert np.abs(fixed - R).max() < 1e-3
    assert rotations.orthonormalise(R * 1.1) is None  # a scale leaked into the pose
    assert rotations.orthonormalise(-R) is None  # a reflection
    assert rotations.orthonormalise(R @ np.diag([1.02, 1, 1])) is not None  # LM-O's worst is ~1.4e-2
    with pytest.raises(Exception, match="not a rotation"):
        p = __import__("pathlib").Path(__import__("tempfile").mkdtemp()) / "g.json"
        jsonio.save_json(p, {0: [{"cam_R_m2c": (R * 1.1).ravel(), "cam_t_m2c": [0, 0, 1], "obj_id": 1}]})
        jsonio.load_scene_gt(p, rotations="nearest")


def test_exporters_skip_images_that_do_not_decode(bp, tmp_path, capsys):
    j = bp / "train_pbr/000000/rgb/000001.jpg"
    j.write_bytes(j.read_bytes()[: len(j.read_bytes()) // 2])
    for target in ("yolo", "coco", "linemod", "webdataset"):
        assert main(["export", target, str(bp), str(tmp_path / target)]) == 0, target
        err = capsys.readouterr().err
        assert "1 images skipped: their rgb file does not decode" in err and "000001.jpg" in err, target
    names = {p.name for p in (tmp_path / "coco/train_pbr").iterdir()}
    assert len(names) == 5 and "train_pbr_000000_000001.jpg" not in names


def test_multi_camera_split_with_per_image_cam_k(tmp_path, capsys):
    root = blenderproc_dataset(tmp_path / "multi", cameras=3)
    rc, lines = _lines(capsys, "validate", str(root))
    assert rc == 0 and not any(line.startswith(("error", "warning")) for line in lines), lines
    note = [line for line in lines if line.startswith("note") and "camera.json" in line]
    assert len(note) == 1 and "6 images use 3 different cam_K, 4 of them not camera.json's" in note[0]
    assert validate_dataset(root).images_checked == 6


def test_blenderproc_without_mask_info_coco(bp, capsys):
    """write_bop(calc_mask_info_coco=False): rgb, depth and the two JSON files only."""
    for chunk in ("000000", "000001"):
        d = bp / "train_pbr" / chunk
        for name in ("mask", "mask_visib"):
            shutil.rmtree(d / name)
        (d / "scene_gt_info.json").unlink()
        (d / "scene_gt_coco.json").unlink()
    rc, lines = _lines(capsys, "validate", str(bp))
    assert rc == 0 and not any(line.startswith(("error", "warning")) for line in lines), lines
    assert any("scene_gt_info.json is absent in 2 of 2 scenes" in line for line in lines)
    rep = validate_dataset(bp)
    assert rep.images_checked == 6 and rep.images_decoded == 6
    assert rep.instances_checked == 0  # nothing per instance can be judged without masks or gt_info
    (bp / "train_pbr/000000/depth/000001.png").unlink()  # the files that remain are still required
    rep = validate_dataset(bp)
    assert [f.file for f in rep.findings if f.severity == "error"] == ["train_pbr/000000/depth/000001.png"]


@pytest.mark.parametrize("kind", ["rgba", "gray", "16bit", "gray_jpeg"])
def test_rgb_format_is_checked_against_its_folder(lmo, bp, kind):
    import cv2

    if kind == "gray_jpeg":
        p = bp / "train_pbr/000000/rgb/000001.jpg"
        cv2.imwrite(str(p), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
        root, want = bp, "got 8-bit with 1 channel(s)"
    else:
        p = next((lmo / "test/000002/rgb").glob("*.png"))
        im = cv2.imread(str(p))
        im = {"rgba": cv2.cvtColor(im, cv2.COLOR_BGR2BGRA), "gray": cv2.cvtColor(im, cv2.COLOR_BGR2GRAY),
              "16bit": im.astype(np.uint16) * 257}[kind]
        cv2.imwrite(str(p), im)
        root = lmo
        want = {"rgba": "got 8-bit with 4 channel(s)", "gray": "got 8-bit with 1 channel(s)",
                "16bit": "got 16-bit with 3 channel(s)"}[kind]
    errs = [f for f in validate_dataset(root).findings if f.severity == "error"]
    assert [(f.file, f.message.split("got ")[-1]) for f in errs] == [(str(p.relative_to(root)), want.split("got ")[-1])]


# ---------------------------------------------------------------- gray sensors, any class names


def _to_gray(root, split="test/000002"):
    """BOP's gray-sensor layout (ITODD): the camera images in gray/, 8-bit single-channel PNG, no rgb/."""
    import cv2

    d = root / split
    (d / "gray").mkdir()
    for p in sorted((d / "rgb").iterdir()):
        cv2.imwrite(str(d / "gray" / p.name), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
    shutil.rmtree(d / "rgb")
    return d / "gray"


def test_gray_folder_is_checked_like_rgb(lmo, capsys):
    import cv2

    before = sorted(f.line() for f in validate_dataset(lmo).findings)  # LM-O's own warnings and notes
    gray = _to_gray(lmo)
    rc, lines = _lines(capsys, "validate", str(lmo))
    assert rc == 0 and not any(line.startswith("error") for line in lines), lines
    assert sorted(f.line() for f in validate_dataset(lmo).findings) == before
    rep = validate_dataset(lmo)
    assert rep.images_checked == 4 and rep.images_decoded == 4
    first, second, third = sorted(gray.iterdir())[:3]
    cv2.imwrite(str(first), cv2.cvtColor(cv2.imread(str(first)), cv2.COLOR_BGR2BGRA))  # 4 channels
    second.write_bytes(second.read_bytes()[:-30])  # truncated
    third.unlink()
    errs = {f.file: f.message for f in validate_dataset(lmo).findings if f.severity == "error"}
    rel = lambda p: str(p.relative_to(lmo))  # noqa: E731
    assert errs[rel(first)] == "gray image must be 8- or 16-bit with 1 channel, got 8-bit with 4 channel(s)"
    assert "truncated" in errs[rel(second)]
    assert errs[rel(third)] == "gray image is missing"
    assert len(errs) == 3, errs


def test_an_rgb_image_in_a_gray_folder_and_a_gray_one_in_rgb(bp):
    """Both folders in one scene: each image is checked against its own folder's format."""
    import cv2

    d = bp / "train_pbr/000000"
    (d / "gray").mkdir()
    for p in sorted((d / "rgb").iterdir()):
        cv2.imwrite(str(d / "gray" / (p.stem + ".png")), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
    assert validate_dataset(bp).errors == 0
    g = sorted((d / "gray").iterdir())[0]
    cv2.imwrite(str(g), cv2.imread(str(sorted((d / "rgb").iterdir())[0])))  # 3 channels in gray/
    errs = [(f.file, f.message) for f in validate_dataset(bp).findings if f.severity == "error"]
    assert errs == [(str(g.relative_to(bp)), "gray image must be 8- or 16-bit with 1 channel, got 8-bit with 3 "
                                            "channel(s)")]


def test_classes_json_may_name_any_classes(bp, tmp_path, capsys):
    """classes.json naming classes that are not citrus: every command names them, none says ripe."""
    (bp / "classes.json").write_text('{"1": "lemon", "2": "lemon", "3": "leaf_marker"}')
    rc, lines = _lines(capsys, "validate", str(bp))
    assert rc == 0 and not any(line.startswith(("error", "warning")) for line in lines), lines
    st = dataset_stats(bp)["train_pbr"]["classes"]
    assert list(st) == ["lemon", "leaf_marker"] and st["lemon"]["obj_ids"] == [1, 2]
    assert st["lemon"]["instances"] + st["leaf_marker"]["instances"] == 18
    assert main(["export", "coco", str(bp), str(tmp_path / "coco")]) == 0
    doc = json.loads((tmp_path / "coco/annotations/instances_train_pbr.json").read_text())
    assert [(c["id"], c["name"], c["supercategory"]) for c in doc["categories"]] == [
        (1, "lemon", "object"), (2, "leaf_marker", "object")]
    assert {a["obj_id"]: a["category_id"] for a in doc["annotations"]} == {1: 1, 2: 1, 3: 2}
    assert main(["export", "yolo", str(bp), str(tmp_path / "yolo"), "--val", "0"]) == 0
    assert yaml.safe_load((tmp_path / "yolo/data.yaml").read_text())["names"] == {0: "lemon", 1: "leaf_marker"}
    capsys.readouterr()
    gts = {int(sid.name): jsonio.load_scene_gt(sid / "scene_gt.json", check_rotation=False)
           for sid in sorted((bp / "train_pbr").iterdir())}
    rows = [{"scene_id": s, "im_id": im, "obj_id": g["obj_id"], "score": 1.0, "R": g["cam_R_m2c"],
             "t": g["cam_t_m2c"], "time": 0.01} for s, by_im in gts.items() for im, lst in by_im.items() for g in lst]
    save_results(tmp_path / "gt_bp-train_pbr.csv", rows)
    rc, lines = _lines(capsys, "eval", "poses", str(tmp_path / "gt_bp-train_pbr.csv"), "--dataset", str(bp),
                       "--split", "train_pbr", "--json")
    assert rc == 0
    acc = json.loads("\n".join(lines))["accuracy"]
    assert set(acc) == {"lemon", "leaf_marker", "mean"} and acc["mean"]["ADD"] == 100.0


@pytest.mark.parametrize("text,msg", [('{"1": "lemon tree"}', "may not contain white space"),
                                      ('{"1": ""}', "must have 1 to 64 characters"),
                                      ('{"1": 7}', "class must be a string"),
                                      ('{"1": "a:b"}', "may not contain")])
def test_classes_json_bad_names(bp, capsys, text, msg):
    (bp / "classes.json").write_text(text)
    assert main(["stats", str(bp)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "classes.json" in err and msg in err
