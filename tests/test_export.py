"""``hwangmod export``: each target read back the way its trainer reads it, compared with the BOP files.

* YOLO: labels re-rasterised as Ultralytics' ``polygon2mask`` does (int32 truncation, cv2.fillPoly) against
  mask_visib; detect boxes against the mask's own box; data.yaml through PyYAML; split by whole scenes.
* COCO: pycocotools' ``COCO()`` loads the file; ``annToMask`` equals mask_visib exactly (RLE) or with
  IoU >= 0.98 (polygons); boxes, ignore rules, 6D fields against scene_gt.
* Linemod: parsed step by step as EfficientPose's ``LineModGenerator`` does (folder ids, example lists,
  the rgb -> mask path rule, first annotation, box from the mask); YAML through PyYAML; poses to 1e-6.
* WebDataset: the standard library's tarfile sees the naming convention; :class:`hwangmod.export.webdataset_reader.ShardDataset`
  equals BopDataset item for item.
* Bad input: one line, exit 2.
"""

from __future__ import annotations

import json
import os
import shutil
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from conftest import write_job
from hwangmod.bop import images, jsonio
from hwangmod.bop.dataset import load_scene
from hwangmod.bop.layout import DatasetLayout
from hwangmod.cli import main
from hwangmod.core.boxes import mask_bbox
from hwangmod.data import BopDataset
from hwangmod.export.common import assign_parts, yaml_scalar
from hwangmod.farm.runner import render_job

SPLIT = "train_pbr"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    job = write_job(d, "ex", scenes=4, views=2, width=160, height=120, extra='engine = "raster"\n')
    render_job(job, progress=False)
    return d / "out-ex"


def _instances(ds, min_visib=0.0):
    """{(scene_id, im_id): [(gt_id, obj_id, visib_fract, mask_visib, gt entry)]} straight from the BOP files."""
    dl = DatasetLayout(ds)
    out = {}
    for sid in dl.scene_ids(SPLIT):
        sl = dl.scene(SPLIT, sid)
        sc = load_scene(sl)
        for im in sc.im_ids:
            rows = []
            for g, (e, i) in enumerate(zip(sc.gt[im], sc.gt_info[im])):
                m = images.load_mask(sl.mask_visib(im, g))
                if m.any() and i["visib_fract"] >= min_visib:
                    rows.append((g, e["obj_id"], i["visib_fract"], m, e))
            out[(sid, im)] = rows
    return out


def _key(sid, im):
    return f"{SPLIT}_{sid:06d}_{im:06d}"


def _iou(a, b):
    u = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / u if u else 1.0


def _ultralytics_mask(coords, W, H):
    """Ultralytics' polygon2mask: coordinates x W/H, truncated to int32, cv2.fillPoly."""
    pts = (np.asarray(coords, float).reshape(-1, 2) * [W, H]).astype(np.int32)
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [pts], 1)
    return m > 0


def _run(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr()


# ---------------------------------------------------------------- YOLO


def test_yolo_detect_boxes_classes_and_scene_split(ds, tmp_path, capsys):
    out = tmp_path / "y"
    rc, _ = _run(["export", "yolo", str(ds), str(out), "--val", "0.25", "--seed", "3"], capsys)
    assert rc == 0
    cfg = yaml.safe_load((out / "data.yaml").read_text())
    assert cfg["names"] == {0: "ripe", 1: "unripe"} and Path(cfg["path"]) == out.resolve()
    assert (out / cfg["train"]).is_dir() and (out / cfg["val"]).is_dir()
    truth = _instances(ds, 0.1)
    parts = {}
    n_lines = 0
    for part in ("train", "val"):
        for lab in sorted((out / "labels" / part).glob("*.txt")):
            img = out / "images" / part / (lab.stem + ".jpg")  # Ultralytics: /images/ -> /labels/, same stem
            assert img.exists()
            _, sid, im = lab.stem.rsplit("_", 2)
            sid, im = int(sid), int(im)
            parts.setdefault(sid, set()).add(part)
            assert img.read_bytes() == DatasetLayout(ds).scene(SPLIT, sid).rgb(im).read_bytes()
            rows = [list(map(float, line.split())) for line in lab.read_text().splitlines()]
            want = truth[(sid, im)]
            assert len(rows) == len(want)
            H, W = 120, 160
            for r, (_, obj, _, m, _) in zip(rows, want):
                assert r[0] == obj - 1  # the paper's index: ripe 0, unripe 1
                cx, cy, w, h = r[1] * W, r[2] * H, r[3] * W, r[4] * H
                x1, y1, x2, y2 = mask_bbox(m)
                box = np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
                assert np.abs(box - [x1, y1, x2 + 1, y2 + 1]).max() <= 0.5  # pixel edges
            n_lines += len(rows)
    assert n_lines > 10 and set(parts) == {0, 1, 2, 3}
    assert all(len(p) == 1 for p in parts.values())  # whole scenes: never in both parts
    assert sum("val" in p for p in parts.values()) == 1  # round(0.25 * 4) scenes held out


def test_yolo_segment_polygons_rasterise_back_to_the_visible_masks(ds, tmp_path, capsys):
    out = tmp_path / "y"
    rc, _ = _run(["export", "yolo", str(ds), str(out), "--task", "segment", "--min-visib", "0", "--val", "0"], capsys)
    assert rc == 0
    cfg = yaml.safe_load((out / "data.yaml").read_text())
    assert cfg["val"] == "images/train"  # nothing held out: val is the train folder
    truth = _instances(ds, 0.0)
    inter = union = 0
    one_piece = 0
    for (sid, im), want in truth.items():
        lines = (out / "labels" / "train" / f"{_key(sid, im)}.txt").read_text().splitlines()
        assert len(lines) == len(want)
        for line, (_, obj, _, m, _) in zip(lines, want):
            vals = line.split()
            assert int(vals[0]) == obj - 1 and len(vals) >= 7 and (len(vals) - 1) % 2 == 0
            coords = np.array(vals[1:], float)
            assert coords.min() >= 0 and coords.max() <= 1
            r = _ultralytics_mask(coords, 160, 120)
            inter += np.count_nonzero(r & m)
            union += np.count_nonzero(r | m)
            n, _ = cv2.connectedComponents(m.view(np.uint8), connectivity=8)
            holes = cv2.findContours(m.view(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)[1]
            if n == 2 and not (holes[0][:, 3] >= 0).any():
                one_piece += 1
                assert np.array_equal(r, m)  # one piece, no hole: exact
            elif m.sum() >= 150:
                assert _iou(r, m) >= 0.95
    assert one_piece > 10
    assert inter / union >= 0.95


def test_yolo_link_hardlinks_and_force_replaces_only_its_own_files(ds, tmp_path, capsys):
    out = tmp_path / "y"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    rc, cap = _run(["export", "yolo", str(ds), str(out)], capsys)
    assert rc == 2 and "not empty (use --force" in cap.err and len(cap.err.strip().splitlines()) == 1
    (out / "labels" / "train").mkdir(parents=True)
    stale = out / "labels" / "train" / "stale.txt"
    stale.write_text("0 0.5 0.5 0.1 0.1\n")
    rc, _ = _run(["export", "yolo", str(ds), str(out), "--link", "--force"], capsys)
    assert rc == 0 and not stale.exists() and (out / "notes.txt").read_text() == "keep me"
    img = next((out / "images" / "train").glob("*.jpg"))
    _, sid, im = img.stem.rsplit("_", 2)
    src = DatasetLayout(ds).scene(SPLIT, int(sid)).rgb(int(im))
    assert os.stat(img).st_ino == os.stat(src).st_ino  # a hard link, not a copy


def test_class_indices_come_from_the_class_map(ds, tmp_path, capsys):
    """A classes.json that swaps the default (obj 1 unripe, obj 2 ripe) swaps every exported class index."""
    swapped = tmp_path / "swapped"
    shutil.copytree(ds, swapped)
    (swapped / "classes.json").write_text('{"1": "unripe", "2": "ripe"}')
    for root, name in ((ds, "a"), (swapped, "b")):
        assert _run(["export", "yolo", str(root), str(tmp_path / name), "--val", "0"], capsys)[0] == 0
        assert _run(["export", "coco", str(root), str(tmp_path / f"c{name}")], capsys)[0] == 0
    for lab in (tmp_path / "a" / "labels" / "train").glob("*.txt"):
        a = [line.split() for line in lab.read_text().splitlines()]
        b = [line.split() for line in (tmp_path / "b" / "labels" / "train" / lab.name).read_text().splitlines()]
        assert [int(r[0]) for r in b] == [1 - int(r[0]) for r in a] and [r[1:] for r in a] == [r[1:] for r in b]
    ca, cb = (json.loads((tmp_path / c / "annotations" / f"instances_{SPLIT}.json").read_text())["annotations"]
              for c in ("ca", "cb"))
    assert [x["category_id"] for x in cb] == [3 - x["category_id"] for x in ca]
    assert [x["obj_id"] for x in cb] == [x["obj_id"] for x in ca]


def test_scene_assignment_is_seeded_and_whole():
    scenes = [("a", i) for i in range(10)]
    p1, p2 = assign_parts(scenes, 0.2, 5), assign_parts(scenes, 0.2, 5)
    assert p1 == p2 and sum(v == "val" for v in p1.values()) == 2
    assert sum(v == "val" for v in assign_parts(scenes, 0.2, 6).values()) == 2
    assert all(v == "train" for v in assign_parts(scenes, 0.0, 0).values())


# ---------------------------------------------------------------- COCO


@pytest.mark.parametrize("seg", ["rle", "polygon"])
def test_coco_loads_in_pycocotools_and_masks_round_trip(ds, tmp_path, capsys, seg):
    from pycocotools.coco import COCO

    out = tmp_path / "c"
    rc, _ = _run(["export", "coco", str(ds), str(out), "--split", SPLIT, "--seg", seg, "--pose", "--amodal"], capsys)
    assert rc == 0
    coco = COCO(str(out / "annotations" / f"instances_{SPLIT}.json"))
    assert {c["id"]: c["name"] for c in coco.loadCats(coco.getCatIds())} == {1: "ripe", 2: "unripe"}
    truth = _instances(ds, 0.0)
    assert len(coco.getImgIds()) == len(truth)
    dl = DatasetLayout(ds)
    n = 0
    for img in coco.loadImgs(coco.getImgIds()):
        assert (out / SPLIT / img["file_name"]).exists() and "/" not in img["file_name"]
        sid, im = img["scene_id"], img["im_id"]
        assert img["file_name"] == _key(sid, im) + ".jpg"
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"], iscrowd=None))
        want = truth[(sid, im)]
        assert [a["gt_id"] for a in anns] == [g for g, *_ in want]
        for a, (g, obj, vf, m, e) in zip(anns, want):
            got = coco.annToMask(a) > 0
            if seg == "rle":
                assert np.array_equal(got, m)
            else:
                assert _iou(got, m) >= 0.98  # holes are filled: the only loss
            x1, y1, x2, y2 = mask_bbox(m)
            assert np.abs(np.array(a["bbox"]) - [x1, y1, x2 - x1 + 1, y2 - y1 + 1]).max() <= 0.5
            assert a["area"] == m.sum() and a["category_id"] == obj and a["iscrowd"] == int(vf < 0.1)
            assert "ignore" not in a  # Detectron2's load_coco_json asserts ignore == 0
            amodal = images.load_mask(dl.scene(SPLIT, sid).mask(im, g))
            assert np.array_equal(coco.annToMask({**a, "segmentation": a["segmentation_amodal"]}) > 0, amodal)
            assert np.allclose(np.reshape(a["cam_R_m2c"], (3, 3)), e["cam_R_m2c"], atol=1e-12)
            assert np.allclose(a["cam_t_m2c"], e["cam_t_m2c"], atol=1e-9)
            n += 1
        assert np.allclose(np.reshape(img["cam_K"], (3, 3)), load_scene(dl.scene(SPLIT, sid)).camera[im]["cam_K"])
    assert n > 20


def test_coco_ignore_modes(ds, tmp_path, capsys):
    low = sum(vf < 0.1 for rows in _instances(ds).values() for _, _, vf, _, _ in rows)
    assert low > 0  # the fixture has low-visibility fruit
    counts = {}
    for mode in ("flag", "drop"):
        out = tmp_path / mode
        assert _run(["export", "coco", str(ds), str(out), "--ignore", mode], capsys)[0] == 0
        doc = json.loads((out / "annotations" / f"instances_{SPLIT}.json").read_text())
        counts[mode] = len(doc["annotations"])
        if mode == "flag":
            assert sum(a["ignore"] for a in doc["annotations"]) == low
            assert all(a["iscrowd"] == 0 for a in doc["annotations"])
        else:
            assert all(a["visib_fract"] >= 0.1 for a in doc["annotations"])
    assert counts["flag"] - counts["drop"] == low


# ---------------------------------------------------------------- Linemod


def _parse_like_linemod_generator(base: Path, object_id: int, train: bool):
    """The steps of EfficientPose's LineModGenerator.__init__ / prepare_dataset / convert_gt, restated."""
    data = base / "data"
    folders = {int(d): data / d for d in os.listdir(data) if (data / d).is_dir()}
    path = folders[object_id]
    with open(path / ("train.txt" if train else "test.txt")) as f:
        examples = [e.strip() for e in f if e != ""]
    gt_dict = yaml.safe_load((path / "gt.yml").read_text())
    info_dict = yaml.safe_load((path / "info.yml").read_text())
    models = yaml.safe_load((base / "models" / "models_info.yml").read_text())
    assert (base / "models" / f"obj_{object_id:02}.ply").exists()
    rgb_dir = os.path.join(str(path), "rgb")
    names = [f for f in os.listdir(rgb_dir) if ".png" in f and f.replace(".png", "") in examples]
    out = []
    for f in names:
        img = os.path.join(rgb_dir, f)
        mask = cv2.imread(img.replace("rgb", "mask"))
        ex = int(f.split(".")[0])
        annos = [a for a in gt_dict[ex] if a["obj_id"] == object_id]
        seg = np.where(mask != 0)
        box = [seg[1].min(), seg[0].min(), seg[1].max(), seg[0].max()]
        K = np.reshape(np.array(info_dict[ex]["cam_K"]), (3, 3))
        out.append((ex, img, annos, box, K, info_dict[ex]))
    return out, models[object_id]


def test_linemod_layout_reads_like_efficientpose(ds, tmp_path, capsys):
    out = tmp_path / "Linemod_preprocessed"
    rc, cap = _run(["export", "linemod", str(ds), str(out), "--test", "0.25"], capsys)
    assert rc == 0 and "01" in cap.out
    truth = _instances(ds, 0.1)
    info_json = jsonio.load_models_info(DatasetLayout(ds).models_info())
    seen = 0
    for obj in (1, 2):
        rows = []
        for train in (True, False):
            part, model = _parse_like_linemod_generator(out, obj, train)
            rows += part
        assert model["diameter"] == pytest.approx(info_json[obj]["diameter"], abs=1e-9)
        keys = [r[0] for r in rows]
        assert len(keys) == len(set(keys)) and len(rows) == sum(
            any(o == obj for _, o, *_ in want) for want in truth.values())
        for _ex, img, annos, box, K, info in rows:
            want = [r for r in truth[(info["scene_id"], info["im_id"])] if r[1] == obj]
            want.sort(key=lambda r: (-r[2], r[0]))  # most visible first
            assert [a["gt_id"] for a in annos] == [r[0] for r in want]
            first = want[0]
            x1, y1, x2, y2 = mask_bbox(first[3])
            assert list(box) == [x1, y1, x2, y2]  # the loader's box belongs to the first annotation
            for a, (_, _, _, _, e) in zip(annos, want):
                assert np.abs(np.reshape(a["cam_R_m2c"], (3, 3)) - e["cam_R_m2c"]).max() <= 1e-6
                assert np.abs(np.array(a["cam_t_m2c"]) - e["cam_t_m2c"]).max() <= 1e-6
            sc = load_scene(DatasetLayout(ds).scene(SPLIT, info["scene_id"]))
            assert np.allclose(K, sc.camera[info["im_id"]]["cam_K"])
            rgb = cv2.cvtColor(cv2.imread(img), cv2.COLOR_BGR2RGB)
            assert np.array_equal(rgb, images.load_rgb(sc.layout.rgb(info["im_id"])))
            ids = cv2.imread(img.replace("rgb", "instances"), cv2.IMREAD_UNCHANGED)
            for k, r in enumerate(want):
                assert np.array_equal(ids == k + 1, r[3])
            seen += 1
    assert seen > 5


def test_the_scene_coco_shortcut_gives_what_the_mask_pngs_give(ds, tmp_path, capsys):
    """Exporters read visible masks from scene_gt_coco's RLE when a scene has it: without the file (the PNG
    path) every output file is the same."""
    bare = tmp_path / "bare"
    shutil.copytree(ds, bare)
    for p in bare.glob(f"{SPLIT}/*/scene_gt_coco.json"):
        p.unlink()
    for argv in (["coco"], ["coco", "--seg", "rle"], ["yolo", "--task", "segment"], ["linemod"]):
        outs = []
        for root in (ds, bare):
            out = tmp_path / f"{argv[0]}-{len(argv)}-{root.name}"
            assert _run(["export", argv[0], str(root), str(out), *argv[1:]], capsys)[0] == 0
            outs.append(out)
        files = sorted(p.relative_to(outs[0]) for p in outs[0].rglob("*") if p.is_file() and p.suffix != ".yaml")
        assert files and files == sorted(p.relative_to(outs[1]) for p in outs[1].rglob("*")
                                         if p.is_file() and p.suffix != ".yaml")
        for f in files:
            a, b = (outs[0] / f).read_bytes(), (outs[1] / f).read_bytes()
            if f.suffix == ".json":
                a, b = (json.loads(x)["annotations"] for x in (a, b))
            assert a == b, f


def test_rle_crop_equals_the_mask_inside_its_box():
    from hwangmod.bop.coco import binary_mask_to_rle
    from hwangmod.export.masks import rle_crop

    rng = np.random.default_rng(0)
    n = 0
    for t in range(300):
        H, W = (int(v) for v in rng.integers(3, 30, 2))
        m = rng.random((H, W)) < rng.random()
        if t % 3 == 0 and W > 5:  # runs over column ends: full-height columns
            m[:] = False
            m[:, 2:4] = True
            m[0, 5] = True
        if not m.any():
            continue
        x1, y1, x2, y2 = mask_bbox(m)
        got = rle_crop(binary_mask_to_rle(m)["counts"], H, (x1, y1, x2 + 1, y2 + 1))
        assert np.array_equal(got, m[y1 : y2 + 1, x1 : x2 + 1]), t
        n += 1
    assert n > 250


def test_yaml_floats_load_back_as_the_same_floats():
    for v in (1e-05, -2.5e-12, 3.0, 0.1, 1e20, 123456789.123, -0.0):
        assert yaml.safe_load(f"x: {yaml_scalar(v)}")["x"] == v


# ---------------------------------------------------------------- WebDataset


def test_webdataset_shards_follow_the_convention_and_equal_bopdataset(ds, tmp_path, capsys):
    from hwangmod.export.webdataset_reader import ShardDataset

    out = tmp_path / "w"
    rc, _ = _run(["export", "webdataset", str(ds), str(out), "--shard-size", "3"], capsys)
    assert rc == 0
    tars = sorted(out.glob("*.tar"))
    assert [t.name for t in tars] == [f"{SPLIT}-{i:06d}.tar" for i in range(3)]  # 8 images, 3 per shard
    order = []
    for t in tars:
        with tarfile.open(t) as tf:
            keys = [m.name.split(".", 1)[0] for m in tf.getmembers()]
            exts = {m.name.split(".", 1)[1] for m in tf.getmembers()}
        runs = [k for i, k in enumerate(keys) if i == 0 or k != keys[i - 1]]
        assert len(runs) == len(set(runs))  # the members of a sample are contiguous
        assert {"rgb.jpg", "depth.png", "json", "mask.000000.png", "mask_visib.000000.png"} <= exts
        order += runs
    assert order == [_key(s, i) for s, i in sorted(_instances(ds))]
    for kw in ({"masks": True}, {"size": (80, 60), "min_visib_fract": 0.3, "skip_empty": True, "masks": True},
               {"classes": [2]}):
        ref = BopDataset(ds, SPLIT, **kw)
        got = list(ShardDataset(out, SPLIT, **kw))
        assert len(got) == len(ref)
        for a, b in zip(got, (ref[i] for i in range(len(ref)))):
            assert a.keys() == b.keys() - {"stem_point", "stem_px"}  # shards hold no models: no stem point
            for k in a:
                assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k
    again = tmp_path / "w2"
    assert _run(["export", "webdataset", str(ds), str(again), "--shard-size", "3"], capsys)[0] == 0
    assert all(t.read_bytes() == (again / t.name).read_bytes() for t in tars)  # reproducible bytes


def test_webdataset_as_a_torch_iterable_dataset(ds, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from hwangmod.export.webdataset_reader import ShardDataset

    out = tmp_path / "w"
    assert _run(["export", "webdataset", str(ds), str(out), "--shard-size", "2"], capsys)[0] == 0
    it = ShardDataset(out, SPLIT).torch()
    assert isinstance(it, torch.utils.data.IterableDataset)
    items = list(torch.utils.data.DataLoader(it, batch_size=None, num_workers=2))
    ref = BopDataset(ds, SPLIT)
    assert sorted((int(x["scene_id"]), int(x["im_id"])) for x in items) == [(r[0].scene_id, r[1]) for r in ref.items]
    first = next(x for x in items if (x["scene_id"], x["im_id"]) == (0, 0))
    assert torch.equal(first["image"], ref.to_torch(ref[0])["image"])


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("target", ["yolo", "coco", "linemod", "webdataset"])
def test_unknown_split_is_one_line_exit_2(ds, tmp_path, capsys, target):
    rc, cap = _run(["export", target, str(ds), str(tmp_path / "o"), "--split", "nope"], capsys)
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "split 'nope' not found (have: train_pbr)" in lines[0]


@pytest.mark.parametrize("argv", [["coco"], ["yolo", "--task", "segment"], ["linemod"], ["webdataset"]])
def test_a_dataset_without_masks_is_one_line_exit_2(ds, tmp_path, capsys, argv):
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    shutil.rmtree(bad / SPLIT / "000001" / "mask_visib")
    rc, cap = _run(["export", argv[0], str(bad), str(tmp_path / "o"), *argv[1:]], capsys)
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "000001: no mask_visib/ folder" in lines[0], cap.err
    rc, _ = _run(["export", "yolo", str(bad), str(tmp_path / "det")], capsys)
    assert rc == 0  # detect boxes come from scene_gt_info: no masks needed


def test_output_inside_the_dataset_and_bad_values_are_refused(ds, tmp_path, capsys):
    for argv, text in ((["yolo", str(ds), str(ds / "yolo")], "must not be the dataset or inside it"),
                       (["yolo", str(ds), str(tmp_path / "o"), "--val", "1.5"], "held-out fraction must be in [0, 1)"),
                       (["coco", str(ds), str(tmp_path / "o"), "--min-visib", "2"], "--min-visib must be in [0, 1]"),
                       (["webdataset", str(ds), str(tmp_path / "o"), "--shard-size", "0"], "--shard-size must be at least 1")):
        rc, cap = _run(["export", *argv], capsys)
        lines = cap.err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and text in lines[0], cap.err
