"""Fruit variety (issue 14, item 4): classes.json, several sizes per class, the ripeness index, the peel.

Oracles: hand-counted class maps, diameters re-measured from the PLY vertices (scipy), the sampler's poses
before the change (hashes taken at commit 1eefa27), valid poses / stats / confusion recomputed here from
scene_gt + classes.json, and the rendered hue (OpenCV) for the peel.
"""

import hashlib
import json
import shutil

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

from conftest import REPO, write_job
from hwangmod.bop import jsonio, layout, valid_poses
from hwangmod.bop.dataset import dataset_classes, load_classes
from hwangmod.bop.ply import read_ply_strict
from hwangmod.cli import main
from hwangmod.core.classes import DEFAULT_CLASSES, ClassMap, ripeness_class
from hwangmod.core.errors import FormatError, SpecError
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job
from hwangmod.scene.assets import load_assets
from hwangmod.scene.fruit import SCHEMA, FruitKinds
from hwangmod.scene.presets import load_preset
from hwangmod.scene.sampler import sample_scene
from hwangmod.track.harvest import HARVEST, NAVIGATION, plan_frame

SIZES = REPO / "meshes" / "sizes" / "models"
SIZE_MAP = {1: "ripe", 2: "unripe", 3: "ripe", 4: "unripe", 5: "ripe", 6: "unripe"}
# sample_scene geometry of the three presets at commit 1eefa27 (before fruit variety), see _fingerprint;
# re-pinned once in issue 25 for hwangmod.core.exact's machine-independent arithmetic (same draws and structure,
# values within 2e-13 relative of the old ones; test_determinism.py holds them across CPUs)
BEFORE = {"volume": "2b89ebc8767e53e4", "canopy": "14be4334b7a4f277", "single": "7e64071ea0624a05"}


def _sizes_job(tmp_path, name="sz", scenes=3, extra='engine = "raster"\n'):
    p = write_job(tmp_path, name, scenes=scenes, views=2, width=96, height=72, extra=extra)
    p.write_text(p.read_text().replace(str(REPO / "meshes" / "models"), str(SIZES)))
    return p


@pytest.fixture(scope="module")
def sized(tmp_path_factory):
    """A rendered (raster engine) dataset over meshes/sizes (obj 1..6 with classes.json)."""
    tmp = tmp_path_factory.mktemp("sized")
    job = _sizes_job(tmp)
    render_job(job, progress=False)
    return load_job(job)


# ---------------------------------------------------------------- classes.json


def test_class_map_reader_and_errors(tmp_path):
    assert load_classes(tmp_path) == {1: "ripe", 2: "unripe"}  # absent: the default
    assert dict(load_classes(SIZES, range(1, 7))) == SIZE_MAP
    cm = load_classes(SIZES)
    assert cm.obj_ids_of("ripe") == [1, 3, 5] and cm.index(4) == 1 and cm.index(5) == 0
    for text, msg in [('{"1": "ripe", "9": "unripe"}', "obj_id 9 .* does not exist"),
                      ('{"1": "ripe", "2": "green fruit"}', "class 'green fruit' may not contain"),
                      ('{"1": "ripe", ', "not valid JSON"), ('["ripe"]', "expected a non-empty object"),
                      ('{"1": "ripe"}', "has no class")]:
        (tmp_path / "classes.json").write_text(text)
        with pytest.raises(FormatError, match=msg) as e:
            load_classes(tmp_path, [1, 2])
        assert "classes.json" in str(e.value) and "\n" not in str(e.value)


def test_sizes_folder_diameters_cover_the_range():
    """meshes/sizes: three sizes per class, 0.87 .. 1.15 of the base models, diameters re-measured."""
    assert json.loads((SIZES / "classes.json").read_text()) == {str(k): v for k, v in SIZE_MAP.items()}
    info = jsonio.load_models_info(SIZES / "models_info.json")
    base = jsonio.load_models_info(REPO / "meshes" / "models" / "models_info.json")
    for o in range(1, 7):
        v = read_ply_strict(SIZES / f"obj_{o:06d}.ply").vertices
        d = pdist(v[ConvexHull(v).vertices]).max()
        assert abs(d - info[o]["diameter"]) < 1e-3
    for b, others in ((1, (3, 5)), (2, (4, 6))):
        ratios = sorted(info[o]["diameter"] / base[b]["diameter"] for o in (b, *others))
        assert ratios[0] == pytest.approx(0.87, abs=1e-3) and ratios[-1] == pytest.approx(1.15, abs=1e-3)
        assert ratios[1] == pytest.approx(1.0, abs=1e-4)


# ---------------------------------------------------------------- sampler


def _fingerprint(job, assets, preset, n=5):
    job.preset = load_preset(REPO / "scenes" / f"{preset}.toml")
    h = hashlib.sha256()
    for k in range(n):
        s = sample_scene(job.preset, job.sampling(), assets, k)
        for f in s["fruits"]:
            h.update(np.int64(f["obj_id"]).tobytes())
            h.update(np.asarray(f["R"]).tobytes())
            h.update(np.asarray(f["t"]).tobytes())
            h.update(json.dumps({k: f["appearance"][k] for k in ("hue_shift", "value_scale", "roughness", "bump")}).encode())
        for o in s["occluders"]:
            h.update(np.asarray(o["R"]).tobytes())
            h.update(np.asarray(o["t"]).tobytes())
        for v in s["views"]:
            h.update(np.asarray(v["R_w2c"]).tobytes())
            h.update(np.asarray(v["t_w2c"]).tobytes())
            h.update(str(v["cycles_seed"]).encode())
    return h.hexdigest()[:16]


def test_default_presets_keep_their_scenes(tmp_path):
    """volume / canopy / single with meshes/models: the same poses, views and main-stream draws as before."""
    job = load_job(write_job(tmp_path, width=320, height=240))
    assets = load_assets(job.job["models"], job.job["occluders"], [1, 2])
    assert {p: _fingerprint(job, assets, p) for p in BEFORE} == BEFORE


def test_sizes_ripeness_and_classes_sampled(tmp_path):
    job = load_job(_sizes_job(tmp_path, scenes=1))
    assets = load_assets(job.job["models"], job.job["occluders"], list(range(1, 7)))
    fr = job.preset["fruit"]
    seen, diam = {}, []
    for k in range(25):
        for f in sample_scene(job.preset, job.sampling(), assets, k)["fruits"]:
            r = f["appearance"]["ripeness"]
            cls = SIZE_MAP[f["obj_id"]]
            lo, hi = fr["ripeness_ripe"] if cls == "ripe" else fr["ripeness_unripe"]
            assert lo <= r <= hi and ripeness_class(r, fr["ripeness_threshold"]) == cls
            seen.setdefault(f["obj_id"], []).append(r)
            diam.append(assets.models_info[f["obj_id"]]["diameter"])
    assert sorted(seen) == [1, 2, 3, 4, 5, 6]  # every size of both classes drawn
    base = jsonio.load_models_info(REPO / "meshes" / "models" / "models_info.json")
    assert min(diam) < 0.9 * base[2]["diameter"] and max(diam) > 1.12 * base[1]["diameter"]
    rs = [r for v in seen.values() for r in v]
    assert np.ptp(rs) > 0.8  # the index spans green .. orange


def test_ripeness_preset_checks(tmp_path):
    fr = {k: f.default for k, f in SCHEMA.items()}
    job = load_job(write_job(tmp_path))
    assets = load_assets(job.job["models"], job.job["occluders"], [1, 2])
    with pytest.raises(SpecError, match="ripeness_ripe"):
        FruitKinds(dict(fr, ripeness_ripe=[0.4, 1.0]), assets)
    with pytest.raises(SpecError, match="ripeness_unripe"):
        FruitKinds(dict(fr, ripeness_unripe=[0.0, 0.5]), assets)
    preset = tmp_path / "p.toml"
    preset.write_text((REPO / "scenes" / "volume.toml").read_text() + "\n")
    text = preset.read_text().replace("[fruit]", "[fruit]\nripeness_threshold = 1.5", 1)
    preset.write_text(text)
    with pytest.raises(SpecError, match="ripeness_threshold"):
        load_preset(preset)


# ---------------------------------------------------------------- a rendered dataset with a map


def test_ripeness_in_scene_gt_and_classes_json_at_root(sized):
    root = sized.out
    assert json.loads((root / "classes.json").read_text()) == {str(k): v for k, v in SIZE_MAP.items()}
    dl = layout.DatasetLayout(root)
    n = 0
    for sid in dl.scene_ids("train_pbr"):
        raw = json.loads(dl.scene("train_pbr", sid).scene_gt.read_text())
        spec = json.loads(dl.scene("train_pbr", sid).scene_spec.read_text())
        for lst in raw.values():
            for g, e in enumerate(lst):
                r = e["ripeness"]
                assert 0.0 <= r <= 1.0 and ripeness_class(r) == SIZE_MAP[e["obj_id"]]
                assert r == pytest.approx(spec["fruits"][g]["appearance"]["ripeness"], abs=1e-6)
                n += 1
    assert n > 0
    assert main(["validate", str(root)]) == 0


def test_valid_poses_and_stats_per_class(sized, capsys):
    root, dl = sized.out, layout.DatasetLayout(sized.out)
    want_counts = {"ripe": 0, "unripe": 0}
    for sid in dl.scene_ids("train_pbr"):
        sl = dl.scene("train_pbr", sid)
        sgt, info = jsonio.load_scene_gt(sl.scene_gt), jsonio.load_scene_gt_info(sl.scene_gt_info)
        lines = sl.valid_poses.read_text().splitlines()
        assert lines[0] == "im_id 1,3,5:ripe 2,4,6:unripe"
        for line in lines[1:]:
            im, *flags = map(int, line.split())
            vis = {SIZE_MAP[g["obj_id"]] for g, i in zip(sgt[im], info[im]) if i["visib_fract"] > 0}
            assert flags == [int("ripe" in vis), int("unripe" in vis)]
        for im in sgt:
            for g in sgt[im]:
                want_counts[SIZE_MAP[g["obj_id"]]] += 1
    assert main(["stats", str(root), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    classes = st["train_pbr"]["classes"]
    assert set(classes) == {"ripe", "unripe"}
    assert {c: v["instances"] for c, v in classes.items()} == want_counts
    assert classes["ripe"]["obj_ids"] == [1, 3, 5]


def test_eval_ripeness_confusion_uses_the_map(sized):
    """Detections = GT poses; a different size of the same class is correct, the other class wrong."""
    from hwangmod.evaluate.data import load_split
    from hwangmod.evaluate.ripeness import MIN_VISIB, evaluate_ripeness

    gt = load_split(sized.out, "train_pbr")
    swap_size = {1: 3, 3: 5, 5: 1, 2: 4, 4: 6, 6: 2}
    swap_class = {1: 2, 3: 4, 5: 6, 2: 1, 4: 3, 6: 5}
    results, want = [], np.zeros((3, 3), int)
    k = 0
    for (sid, im), img in sorted(gt.images.items()):
        for g, inf in zip(img["gts"], img["infos"]):
            if inf["visib_fract"] < MIN_VISIB:
                continue
            o = g["obj_id"]
            wrong = k % 3 == 0
            pred = swap_class[o] if wrong else swap_size[o]
            results.append({"scene_id": sid, "im_id": im, "obj_id": pred, "score": 1.0, "R": g["cam_R_m2c"],
                            "t": g["cam_t_m2c"], "time": -1})
            row = 0 if SIZE_MAP[o] == "ripe" else 1
            want[row, 0 if SIZE_MAP[pred] == "ripe" else 1] += 1
            k += 1
    rep = evaluate_ripeness(results, gt)
    assert rep["confusion"]["rows_gt"] == ["ripe", "unripe", "spurious"]
    got = np.array(rep["confusion"]["matrix"])[:2, :2]
    assert (got == want[:2, :2]).all() and rep["correct"] == int(np.trace(want))


def test_track_harvest_order_uses_ripe_ids():
    t = np.array([[0, 0, 250.0], [0, 0, 200.0], [0, 0, 100.0]])
    p = plan_frame([3, 2, 4], t, ripe_ids=[1, 3, 5])  # obj 3 ripe, obj 2 / 4 unripe
    assert p.mode == HARVEST and p.order == [0]
    assert plan_frame([3, 2, 4], t).mode != HARVEST  # the default map: no obj 1 -> no ripe fruit
    assert plan_frame([5], np.array([[0, 0, 900.0]]), ripe_ids=[1, 3, 5]).mode == NAVIGATION


def test_valid_poses_columns_roundtrip(tmp_path):
    cm = ClassMap(SIZE_MAP)
    sgt = {0: [{"obj_id": 3}, {"obj_id": 6}], 1: [{"obj_id": 4}]}
    info = {0: [{"visib_fract": 0.4}, {"visib_fract": 0.0}], 1: [{"visib_fract": 1.0}]}
    flags = valid_poses.scene_flags(sgt, info, cm)
    assert flags == {0: [1, 0], 1: [0, 1]}
    valid_poses.write_valid_poses(tmp_path / "v.txt", flags, cm)
    cols, back = valid_poses.read_valid_poses_columns(tmp_path / "v.txt")
    assert cols == [("ripe", [1, 3, 5]), ("unripe", [2, 4, 6])] and back == flags
    summ = valid_poses.split_summary({0: (sgt, info)}, cm)
    assert summ[3]["name"] == "ripe" and summ[6]["hidden_instances"] == 1
    assert valid_poses.class_columns([1, 2]) == [("ripe", [1]), ("unripe", [2])]  # the default, as before


# ---------------------------------------------------------------- defaults and bad input


def test_no_classes_json_behaves_as_today(tmp_path):
    job = write_job(tmp_path, "plain", scenes=1, views=1, width=96, height=72, extra='engine = "raster"\n')
    render_job(job, progress=False)
    root = load_job(job).out
    assert not (root / "classes.json").exists()
    assert dataset_classes(root) == DEFAULT_CLASSES
    sl = layout.DatasetLayout(root).scene("train_pbr", 0)
    assert sl.valid_poses.read_text().splitlines()[0] == "im_id 1:ripe 2:unripe"
    assert all("ripeness" in e for lst in json.loads(sl.scene_gt.read_text()).values() for e in lst)


def test_bad_classes_json_exit_2(tmp_path, sized, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(sized.out, ds)
    for text, msg in [('{"1": "ripe", "7": "unripe"}', "does not exist"), ('{"1": "ripe", "2": "mandarin orange"}',
                                                                              "may not contain"), ("{oops", "not valid JSON")]:
        (ds / "classes.json").write_text(text)
        assert main(["stats", str(ds)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "classes.json" in err and msg in err
        assert main(["validate", str(ds)]) == 1  # validate reports it as a finding
        assert "classes.json" in capsys.readouterr().out
    # the job's models folder: a map naming a missing model stops the render with exit 2
    models = tmp_path / "models"
    shutil.copytree(SIZES, models)
    (models / "classes.json").write_text('{"1": "ripe", "2": "unripe", "9": "ripe"}')
    job = _sizes_job(tmp_path, "bad", scenes=1)
    job.write_text(job.read_text().replace(str(SIZES), str(models)))
    assert main(["render", str(job), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "classes.json" in err[-1] and "does not exist" in err[-1]


def test_merge_requires_the_same_map(tmp_path, sized):
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(sized.out, a)
    shutil.copytree(sized.out, b)
    (b / "classes.json").write_text('{"1": "unripe", "2": "ripe", "3": "ripe", "4": "unripe", "5": "ripe", "6": "unripe"}')
    assert main(["merge", str(tmp_path / "m"), str(a), str(b)]) == 2
    assert main(["merge", str(tmp_path / "m2"), str(a), str(a)]) == 0
    assert json.loads((tmp_path / "m2" / "classes.json").read_text()) == {str(k): v for k, v in SIZE_MAP.items()}


# ---------------------------------------------------------------- the peel in Cycles


@pytest.mark.slow
@pytest.mark.render
def test_rendered_hue_moves_green_to_orange_with_ripeness():
    """Mean hue of the fruit's visible pixels (index pass) decreases (green 100+ deg -> orange ~40 deg) as
    the ripeness index grows; the mask is the same for every r (shading only)."""
    pytest.importorskip("bpy")
    import cv2

    from hwangmod.core.geometry import intrinsics, look_at
    from hwangmod.render.blender import BlenderRenderer

    assets = load_assets(REPO / "meshes" / "models", REPO / "meshes" / "occluders", [1, 2])
    cfg = {"width": 64, "height": 64, "samples": 4, "adaptive_threshold": 0.0, "denoiser": "none",
           "light_bounces": 2, "threads": 1, "filter_width": 0.01, "depth_scale": 0.1}
    K = intrinsics(200.0, 200.0, 31.5, 31.5)
    R, t = look_at(np.array([0.0, -300.0, 100.0]), [0, 0, 0])
    ren = BlenderRenderer(cfg)
    hues, masks = [], []
    for r in (0.0, 0.3, 0.6, 1.0):
        app = {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.5, "bump": 0.1, "ripeness": r, "peel_seed": 3.0,
               "gland_mm": 1.0, "blemish": 0.0, "wind_scar": 0.0, "sooty_mould": 0.0, "calyx_mm": 4.5}
        spec = {"image": {"width": 64, "height": 64, "K": K},
                "fruits": [{"obj_id": 2, "model": "", "R": np.eye(3), "t": np.zeros(3), "appearance": app}],
                "occluders": [], "background": {"kind": "sky"}, "views": [{"R_w2c": R, "t_w2c": t, "cycles_seed": 3}],
                "lights": {"sun": {"elevation_deg": 45.0, "azimuth_deg": 30.0, "strength": 3.0, "temperature_k": 5500,
                                   "color": [1, 1, 1]}, "sky_strength": 0.5, "points": []}}
        ren.build(spec, assets)
        p = ren.render_view(spec["views"][0])
        m = p["index"] == 1
        h = cv2.cvtColor(p["rgb"], cv2.COLOR_RGB2HSV_FULL)[..., 0][m].astype(float) * 360 / 256
        hues.append(float(np.mean(h)))
        masks.append(m)
    assert all(a > b + 5 for a, b in zip(hues, hues[1:])), hues
    assert hues[0] > 90 and hues[-1] < 60, hues
    assert all((m == masks[0]).all() for m in masks) and masks[0].sum() > 300


def test_sizes_folder_is_reproducible(tmp_path):
    """meshes/regenerate.py --sizes (mesh.assets.build_sizes) rebuilds meshes/sizes byte for byte."""
    from hwangmod.mesh.assets import build_sizes

    for kind in ("models", "models_eval"):
        shutil.copytree(REPO / "meshes" / kind, tmp_path / kind)
    written = build_sizes(tmp_path)
    assert len(written) == 15
    for p in sorted((REPO / "meshes" / "sizes").rglob("*")):
        if p.is_file():
            rel = p.relative_to(REPO / "meshes")
            assert (tmp_path / rel).read_bytes() == p.read_bytes(), rel


def test_train_targets_use_the_class_index():
    """The heatmap channel is the class of the map (obj 5 -> ripe 0, obj 4 -> unripe 1), not obj_id - 1."""
    pytest.importorskip("torch")
    from hwangmod.pose.train import ModelPoints, encode

    pts = {o: np.random.default_rng(o).normal(0, 20, (64, 3)) for o in range(1, 7)}
    mp = ModelPoints(pts, {o: 60.0 for o in pts}, {o: True for o in pts})
    K = np.array([[300.0, 0, 64], [0, 300.0, 48], [0, 0, 1]])
    item = {"K": K, "obj_ids": [5, 4], "R": [np.eye(3)] * 2, "t": [np.array([-30.0, 0, 500]), np.array([30.0, 0, 500])],
            "visib_fract": [1.0, 1.0]}
    enc = encode(item, 128, 96, mp, 2, classes=ClassMap(SIZE_MAP))
    peaks = [np.unravel_index(np.argmax(enc["hm"][c]), enc["hm"][c].shape) for c in (0, 1)]
    assert enc["hm"].max(axis=(1, 2)).tolist() == [1.0, 1.0]
    assert peaks[0][1] < peaks[1][1]  # ripe (obj 5, left) in channel 0, unripe (obj 4, right) in channel 1
    assert encode(item, 128, 96, mp, 2)["hm"].max() == 0.0  # the default map has no obj 4 / 5: no targets


def test_validate_checks_ripeness(tmp_path, sized, capsys):
    """Out of 0..1, or a ripe fruit less ripe than an unripe one of the same scene -> an error finding."""
    ds = tmp_path / "ds"
    shutil.copytree(sized.out, ds)
    p = layout.DatasetLayout(ds).scene("train_pbr", 0).scene_gt
    good = p.read_text()
    d = json.loads(good)
    d["0"][0]["ripeness"] = 1.5
    p.write_text(json.dumps(d))
    assert main(["validate", str(ds)]) == 1
    assert "ripeness 1.5 is not a number in 0..1" in capsys.readouterr().out
    d = json.loads(good)
    lst = [e for im in d.values() for e in im]
    ripe = next(e for e in lst if SIZE_MAP[e["obj_id"]] == "ripe")
    unripe = next(e for e in lst if SIZE_MAP[e["obj_id"]] == "unripe")
    for im in d.values():
        for e in im:
            if e["obj_id"] == ripe["obj_id"]:
                e["ripeness"] = 0.2
            if e["obj_id"] == unripe["obj_id"]:
                e["ripeness"] = 0.3
    p.write_text(json.dumps(d))
    assert main(["validate", str(ds)]) == 1
    assert "ripeness does not agree with the classes" in capsys.readouterr().out


def test_one_class_job_writes_a_consistent_map(tmp_path):
    """A preset with only ripe fruit over meshes/sizes: models/ holds obj 1, 3, 5 and classes.json exactly them."""
    preset = tmp_path / "preset_ripe.toml"
    text = (REPO / "scenes" / "volume.toml").read_text()
    preset.write_text(text.replace('classes = ["ripe", "unripe"]', 'classes = ["ripe"]').replace("class_weights = [1.0, 1.0]", "class_weights = [1.0]"))
    job = _sizes_job(tmp_path, "ripe", scenes=1)
    job.write_text(job.read_text().replace(str(REPO / "scenes" / "volume.toml"), str(preset)))
    render_job(job, progress=False)
    root = load_job(job).out
    assert json.loads((root / "classes.json").read_text()) == {"1": "ripe", "3": "ripe", "5": "ripe"}
    assert sorted(jsonio.load_models_info(root / "models" / "models_info.json")) == [1, 3, 5]
    assert main(["validate", str(root)]) == 0
    sl = layout.DatasetLayout(root).scene("train_pbr", 0)
    assert sl.valid_poses.read_text().splitlines()[0] == "im_id 1,3,5:ripe"


def test_predict_reports_the_class_obj_id():
    """decode: heatmap channel c -> the map's obj_id for class c (training with classes.json), else c + 1."""
    torch = pytest.importorskip("torch")
    from hwangmod.core.classes import class_obj_ids
    from hwangmod.pose.predict import decode

    out = {"cls": torch.full((1, 2, 6, 8), -10.0), "trans": torch.zeros((1, 3, 6, 8)),
           "rot": torch.zeros((1, 3, 6, 8)), "box": torch.zeros((1, 4, 6, 8))}
    out["cls"][0, 0, 2, 3] = 10.0  # one ripe peak
    out["cls"][0, 1, 4, 6] = 10.0  # one unripe peak
    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    assert sorted(d[0] for d in decode(out, K)) == [1, 2]
    cm = ClassMap({3: "ripe", 4: "unripe", 5: "ripe", 6: "unripe"})
    assert class_obj_ids(cm) == [3, 4]
    assert sorted(d[0] for d in decode(out, K, class_obj_ids=class_obj_ids(cm))) == [3, 4]
