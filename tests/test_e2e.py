"""``hwangmod e2e`` end to end with a tiny budget: every headline key against a stand-in model of known
errors (re-derived here from the GT files, without the evaluator), the same seed giving the same report,
disjoint training and test data, predictions that read no ground truth, and the real-photo test."""

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hwangmod.e2e import adds_at_10, format_report, part_seeds, run_e2e, wilson_interval  # noqa: E402

torch.set_num_threads(1)


def test_wilson_interval_against_known_values():
    # Wilson 95 % intervals (z = 1.96), e.g. 45 of 50: 78.6 .. 95.7 %, 0 of 10: 0 .. 27.8 %
    lo, hi = wilson_interval(45, 50)
    assert abs(lo - 78.64) < 0.05 and abs(hi - 95.65) < 0.05
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and abs(hi - 27.75) < 0.05
    assert wilson_interval(0, 0) is None
    # at 300 instances near 90 % the interval is +-3.4 points: the "+-3" sizing
    lo, hi = wilson_interval(270, 300)
    assert 6.0 < hi - lo < 7.0


def test_adds_pools_instances_over_classes():
    inst = [{"adi": 1.0, "diameter": 70.0}, {"adi": 8.0, "diameter": 70.0}, {"adi": np.inf, "diameter": 60.0},
            {"adi": 5.0, "diameter": 60.0}]
    r = adds_at_10(inst)
    assert r["value"] == 50.0 and r["instances"] == 4 and r["ci95"][0] < 50 < r["ci95"][1]


TILT = 20.0  # deg, about the model x axis: the stem tilts by exactly this
OFFSET = np.array([3.0, 4.0, 0.0])  # mm: a 5 mm translation error


def _rot_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _gt(root):
    """{(scene, im): [(gt_id, gt entry, gt_info entry)]} straight from the BOP files."""
    from hwangmod.bop import jsonio, layout

    dl, out = layout.DatasetLayout(root), {}
    for sid in dl.scene_ids("test"):
        sl = dl.scene("test", sid)
        gt, info = jsonio.load_scene_gt(sl.scene_gt), jsonio.load_scene_gt_info(sl.scene_gt_info)
        for im in gt:
            out[(sid, im)] = [(g, e, i) for g, (e, i) in enumerate(zip(gt[im], info[im]))]
    return out


def _roles(gts) -> dict[int, str]:
    """The oracle's plan for a multi-fruit image: gt_id % 3 == 2 "missed"; gt_id % 3 == 1 "flipped" (the
    other class) where its box overlaps no other fruit's (amodal box IoU < 0.2, so the wrong-class
    detection cannot take a neighbour's GT); the rest "right"."""
    from hwangmod.core.boxes import iou_matrix

    b = np.array([[x, y, x + w, y + h] for _, _, i in gts for x, y, w, h in [i["bbox_obj"]]], float).reshape(-1, 4)
    ov = iou_matrix(b, b) - np.eye(len(b))
    return {g: "missed" if g % 3 == 2 else "flipped" if g % 3 == 1 and ov[k].max(initial=0) < 0.2 else "right"
            for k, (g, _, _) in enumerate(gts)}


def oracle(run, dataset, split, csv, threads=1, depth_fit=None):
    """A stand-in model with known errors (the harness is model-agnostic): single-fruit sets get every
    fruit with the stem tilted by TILT and t off by OFFSET; multi-fruit sets get the exact pose of every
    fruit with visib >= 0.1 except the missed ones, the flipped ones with the other class (scored lower)."""
    from hwangmod.evaluate.results import save_results

    rows, single = [], "single" in str(dataset)
    for (sid, im), gts in sorted(_gt(dataset).items()):
        roles = _roles(gts)
        for g, e, i in gts:
            R, t = np.asarray(e["cam_R_m2c"], float), np.asarray(e["cam_t_m2c"], float)
            o, score = e["obj_id"], 0.9
            if single:
                R, t = R @ _rot_x(TILT), t + OFFSET
            elif i["visib_fract"] < 0.1 or roles[g] == "missed":
                continue
            elif roles[g] == "flipped":
                o, score = 3 - o, 0.5
            rows.append({"scene_id": sid, "im_id": im, "obj_id": o, "score": score, "R": R, "t": t, "time": 0.01})
    save_results(csv, rows)
    return {"images": len(_gt(dataset)), "detections": len(rows), "fps": 100.0}


@pytest.mark.slow
def test_e2e_report_against_an_oracle(tmp_path):
    """Every headline key of the report equals what the oracle's known errors and the GT files imply,
    computed here without the evaluator."""
    from scipy.spatial import cKDTree

    from hwangmod.bop.dataset import load_models
    from hwangmod.pose.train import Trainer

    out = tmp_path / "e2e"
    rep = run_e2e(out, budget_min=0.05, scenes=2, engine="raster", phi=0, threads=1, progress=False,
                  trainer=Trainer, predict=oracle, steps=2, preset="orchard")
    saved = json.loads((out / "report.json").read_text())
    assert saved["preset"] == "orchard" and saved["input"] == "rgbd" and saved["steps"] == 2 == saved["steps_asked"]
    assert json.loads((out / "run" / "history.json").read_text())[-1]["step"] == 2
    # single-fruit test: every fruit found with a 20 deg stem tilt and a 5 mm offset
    single = _gt(out / "test-single")
    valid = [(k, g, e) for k, gts in single.items() for g, e, i in gts if i["visib_fract"] >= 0.1]
    info, meshes = load_models(out / "test-single" / "models_eval")
    hits = 0
    for _, _, e in valid:
        pts = meshes[e["obj_id"]].vertices
        R, t = np.asarray(e["cam_R_m2c"], float), np.asarray(e["cam_t_m2c"], float)
        pg, pp = pts @ R.T + t, pts @ (R @ _rot_x(TILT)).T + t + OFFSET
        hits += cKDTree(pp).query(pg)[0].mean() < 0.1 * info[e["obj_id"]]["diameter"]
    assert saved["ADD-S@10%_instances"] == len(valid) > 0
    assert saved["ADD-S@10%"] == pytest.approx(100 * hits / len(valid))
    s, te = saved["stem_axis_err_deg"], saved["t_err_mm"]
    assert s["median"] == pytest.approx(TILT) and s["p90"] == pytest.approx(TILT) and s["within_15"] == 0.0
    assert te["median"] == pytest.approx(5.0) and te["within_10pct_diameter"] == 100.0  # 5 < 5.76 mm
    assert s["instances"] == te["instances"] == len(valid) == s["matched"]
    # multi-fruit (orchard) test: a third missed, a third with the wrong class, counted from the GT files
    multi = [(_roles(gts)[g], i) for gts in _gt(out / "test-multi").values() for g, e, i in gts]
    elig = [r for r, i in multi if i["visib_fract"] >= 0.1]
    half = [r for r, i in multi if i["visib_fract"] >= 0.5]
    assert "flipped" in elig and "missed" in elig and "right" in elig
    assert saved["detection_recall_gt_fruit"] == len(elig) and saved["ripeness_accuracy_all_fruit"] == len(half)
    assert saved["detection_recall"] == pytest.approx(1 - elig.count("missed") / len(elig))
    assert saved["detection_precision"] == 1.0
    assert saved["ripeness_accuracy"] == pytest.approx(elig.count("right") / (len(elig) - elig.count("missed")))
    assert saved["ripeness_accuracy_all"] == pytest.approx(half.count("right") / len(half))
    assert saved["ADD-S@10%_multi"] == pytest.approx(100 * elig.count("right") / len(elig))
    assert saved["stem_axis_err_deg_multi"]["median"] == pytest.approx(0.0, abs=1e-6)
    # populations, CPU seconds, load
    for key in ("ADD-S@10%", "detection_recall", "ripeness_accuracy_all", "stem_axis_err_deg", "t_err_mm"):
        assert key in saved["populations"], key
    assert "visib_fract >= 0.1" in saved["populations"]["detection_recall"]
    assert "visib_fract >= 0.5" in saved["populations"]["ripeness_accuracy_all"]
    cpu = saved["cpu_s"]
    assert set(cpu) == {"render", "train", "predict", "evaluate", "total"} and min(cpu.values()) > 0
    assert cpu["total"] == pytest.approx(sum(v for k, v in cpu.items() if k != "total"))
    la = saved["load_average"]
    assert la["samples"] >= 1 and la["max_1min"] >= la["mean_1min"] >= 0 and la["cores"] >= 1
    assert rep["total_s"] == saved["total_s"] > 0
    assert "stem axis: median 20.0 deg" in format_report(rep)


def test_part_seeds_never_share_a_seed_between_training_and_test():
    train = {v for s in range(200) for k, v in part_seeds(s).items() if k.startswith("train")}
    test = {v for s in range(200) for k, v in part_seeds(s).items() if k.startswith("test")}
    assert not train & test and len(train) == len(test) == 400


TIMING = ("cpu_s", "wall_s", "load_average", "total_s", "render_s", "train_s", "fps", "test-single_fps",
          "test-multi_fps")


def _untimed(rep):
    rep = {k: v for k, v in rep.items() if k not in TIMING}
    rep["real_test"] = {k: v for k, v in rep["real_test"].items() if k != "contact_sheet"}  # OUT/...
    rep["variants"] = {w: {n: {k: x for k, x in c.items() if k != "fps"} for n, c in v.items()}
                       for w, v in rep["variants"].items()}
    return rep


@pytest.mark.slow
def test_e2e_same_seed_same_report_disjoint_data_no_gt_at_predict_time_and_real_photos(tmp_path):
    import hashlib
    import shutil

    from hwangmod.export.coco import export_coco
    from hwangmod.farm.runner import render_job
    from hwangmod.pose.predict import predict_images, predict_split
    from hwangmod.pose.train import Trainer
    from tests.conftest import write_job

    # "real" photos: rendered images of another seed, exported as COCO boxes
    job = write_job(tmp_path, "photos", scenes=2, views=2, width=160, height=120, extra='engine = "raster"\n')
    job.write_text(job.read_text().replace("[job]\n", '[job]\nsplit = "test"\n').replace("seed = 7\n", "seed = 999\n"))
    render_job(job, progress=False)
    export_coco(tmp_path / "out-photos", tmp_path / "photos")
    kw = dict(budget_min=0.05, scenes=2, engine="raster", phi=0, threads=1, progress=False, trainer=Trainer,
              predict=predict_split, steps=3, preset="volume", seed=5, real_test=tmp_path / "photos",
              predict_images=predict_images)
    a = run_e2e(tmp_path / "a", **kw)
    b = run_e2e(tmp_path / "b", **kw)
    assert json.loads(json.dumps(_untimed(a), default=float)) == json.loads(json.dumps(_untimed(b), default=float))
    assert a["input"] == "rgb" and a["real_test"]["input"].startswith("rgb")
    r = a["real_test"]
    assert r["photos"] == 4 and r["gt_boxes"] > 0 and (tmp_path / "a" / "real_test_contact.png").exists()
    assert all(v is None or 0 <= v <= 1 for v in (r["recall"], r["precision"], r["AP50"]))
    assert sum(r["predicted_classes"].values()) == r["detections"]
    # training and test sets: other job seeds, and not one identical image
    assert a["seeds"] == part_seeds(5)

    def digests(root):
        return {hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("rgb/*")}

    train, test = digests(tmp_path / "a" / "train"), digests(tmp_path / "a" / "test-single") | digests(tmp_path / "a" / "test-multi")
    assert train and test and not train & test
    # prediction reads no ground truth: the same results on a copy without scene_gt*, masks and depth/
    src, bare = tmp_path / "a" / "test-multi", tmp_path / "bare"
    shutil.copytree(src, bare)
    for p in [*bare.rglob("scene_gt*.json"), *bare.rglob("mask"), *bare.rglob("mask_visib"), *bare.rglob("depth")]:
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    assert not list(bare.rglob("scene_gt.json")) and not list(bare.rglob("mask"))
    rows = []
    for root in (src, bare):
        csv = tmp_path / f"{root.name}_x-test.csv"
        predict_split(tmp_path / "a" / "run", root, "test", csv, progress=False, min_score=0.0)
        rows.append([ln.rsplit(",", 1)[0] for ln in csv.read_text().splitlines()])  # the time column aside
    assert len(rows[0]) > 1 and rows[0] == rows[1]


@pytest.mark.slow
def test_cross_domain_table_is_train_by_test(tmp_path):
    from hwangmod.e2e import run_cross_domain
    from hwangmod.pose.predict import predict_split
    from hwangmod.pose.train import Trainer

    rep = run_cross_domain(tmp_path / "x", train_presets=("volume", "single"), test_presets=("single", "canopy"),
                           train_scenes=2, test_scenes=2, steps=3, engine="raster", phi=0, threads=1, progress=False,
                           trainer=Trainer, predict=predict_split)
    saved = json.loads((tmp_path / "x" / "cross_domain.json").read_text())
    assert list(saved["table"]) == ["volume", "single"] and saved["steps"] == 3
    for row in saved["table"].values():
        assert list(row) == ["single", "canopy"]
        for cell in row.values():
            assert 0 <= cell["ADD-S@10%"] <= 100 and cell["instances"] > 0
            assert all(cell[k] is None or 0 <= cell[k] <= 1 for k in ("detection_recall", "ripeness_accuracy_all"))
    # each model trained exactly the steps asked for, whatever the preset's image count
    for preset in ("volume", "single"):
        hist = json.loads((tmp_path / "x" / f"run-{preset}" / "history.json").read_text())
        assert hist[-1]["step"] == 3
    # every cell's instance count is the test set's GT with visib >= 0.1, counted from its files
    for row in rep["table"].values():
        for test in ("single", "canopy"):
            n = sum(i["visib_fract"] >= 0.1 for gts in _gt(tmp_path / "x" / f"test-{test}").values() for _, _, i in gts)
            assert row[test]["instances"] == n > 0


def test_rgbd_model_is_refused_on_photos_without_depth(tmp_path):
    import cv2

    from hwangmod.core.errors import HwangmodError

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "a.json").write_text(json.dumps({"images": [{"id": 1, "file_name": "a.png", "width": 8, "height": 8}],
                                                 "annotations": [], "categories": []}))
    with pytest.raises(HwangmodError, match="an rgbd model cannot run on them: use --input rgb"):
        run_e2e(tmp_path / "o", real_test=tmp_path, input="rgbd", trainer=None, predict=None)
    assert not (tmp_path / "o").exists()  # refused before anything was rendered


def test_assets_come_from_the_checkout_or_a_given_folder(tmp_path, monkeypatch):
    """The proof renders from scenes/ and meshes/: the source checkout's by default, a given folder's on
    request, and an installed copy without them is one line naming --assets."""
    from hwangmod import e2e
    from hwangmod.core.errors import HwangmodError

    assert (e2e.asset_root() / "scenes" / "orchard.toml").is_file()
    for d in ("scenes", "meshes/models", "meshes/occluders"):
        (tmp_path / "a" / d).mkdir(parents=True)
    assert e2e.asset_root(tmp_path / "a") == tmp_path / "a"
    job = e2e._job(tmp_path / "j.toml", "orchard", tmp_path / "o", 1, 3, "train_pbr", "raster", 64, 48, 1, tmp_path / "a")
    assert str(tmp_path / "a" / "scenes" / "orchard.toml") in job.read_text()
    monkeypatch.setattr(e2e, "CHECKOUT", tmp_path / "site-packages")
    with pytest.raises(HwangmodError, match="not a source checkout.*--assets DIR"):
        e2e.asset_root()


def test_render_size_per_preset_and_refused_sizes(tmp_path):
    """--render-size: WxH or a pair, the preset's RENDER_SIZE by default; a bad one is refused before
    anything is rendered."""
    from hwangmod import e2e
    from hwangmod.core.errors import HwangmodError

    assert e2e._render_size("320x240", "orchard") == (320, 240) == e2e._render_size((320, 240), None)
    assert all(e2e._render_size(None, p) == e2e.RENDER_SIZE[p] for p in e2e.E2E_PRESETS)
    for bad, msg in (("320", "must be WxH"), ("axb", "must be WxH"), ("16x12", "32 to 4096")):
        with pytest.raises(HwangmodError, match=msg):
            run_e2e(tmp_path / "o", render_size=bad, trainer=None, predict=None)
    assert not (tmp_path / "o").exists()


def test_cuda_without_a_gpu_is_refused_before_rendering(tmp_path, monkeypatch):
    """--device cuda where torch sees no GPU: one line, and nothing rendered (it used to fail after the render)."""
    import torch

    from hwangmod.core.errors import HwangmodError
    from hwangmod.pose.train import Trainer

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(HwangmodError, match="--device cuda, but torch sees no CUDA GPU"):
        run_e2e(tmp_path / "o", device="cuda", trainer=Trainer, predict=None)
    assert not (tmp_path / "o").exists()


def test_budget_sizes_the_multi_fruit_sets_by_the_presets_cost(tmp_path, monkeypatch):
    """Without --scenes, the hedgerow (orchard) gets SCENE_SHARE of the volume's multi-fruit and SINGLE_SHARE
    of its single-fruit training scenes per budget-minute (a hedgerow scene costs ~20x), the single-fruit test
    set stays; --scenes sets every part alike. The job files say how many were asked for."""
    import tomllib

    from hwangmod import e2e
    from hwangmod.farm import runner

    class Stop(Exception):
        pass

    def counts(preset, scenes):
        asked = {}

        def fake(job, progress=True):
            spec = tomllib.loads(Path(job).read_text())["job"]
            asked[Path(spec["output"]).name] = spec["scenes"]
            if len(asked) == 4:
                raise Stop

        monkeypatch.setattr(runner, "render_job", fake)
        with pytest.raises(Stop):
            run_e2e(tmp_path / f"{preset}{scenes}", budget_min=15, scenes=scenes, engine="raster", preset=preset,
                    trainer=None, predict=None, progress=False)
        return asked

    vol, orc = counts("volume", None), counts("orchard", None)
    assert vol["train-multi"] == vol["train-single"] == int(150 * e2e.SCENE_SHARE["volume"]) == 75
    assert vol["test-multi"] == 30
    assert orc["train-single"] == int(150 * e2e.SINGLE_SHARE["orchard"]) == 60
    assert orc["train-multi"] == 20 and orc["test-multi"] == 10  # max(20, 150 x SCENE_SHARE 0.1), the minimum 10
    assert orc["test-single"] == vol["test-single"] == 165  # >= 300 single-fruit instances either way
    assert set(counts("orchard", 4).values()) <= {4, 10}
