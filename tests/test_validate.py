"""validate: a clean dataset has zero findings; a catalogue of corruptions is each caught with the right
message (exit 1, no traceback). stats: numbers against counts computed here from the JSON files.

The clean dataset is rendered with the bpy-free raster engine (exact depth and index passes), so these
tests run without Blender; test_render.py validates a Cycles-rendered dataset as well.
"""

import json
import shutil

import cv2
import numpy as np
import pytest

from conftest import write_job
from hwangmod.bop import jsonio
from hwangmod.classes import HARVEST_RANGE_MM
from hwangmod.cli import main
from hwangmod.farm.runner import render_job
from hwangmod.stats import Hist, dataset_stats
from hwangmod.validate import validate_dataset


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    job = write_job(d, "clean", scenes=2, views=3, width=128, height=96, extra='engine = "raster"\n')
    text = job.read_text().replace('[job]\n', '[job]\nsplit = "test"\n')
    job.write_text(text)
    render_job(job, progress=False)
    return d / "out-clean"


@pytest.fixture
def ds(clean, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(clean, dst)
    return dst


S0 = "test/000000"


def _edit_json(path, fn):
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def _visible(ds, n=2):
    """(im_id, [gt_ids]) of an image of scene 0 with >= n fully separate visible instances."""
    info = jsonio.load_scene_gt_info(ds / S0 / "scene_gt_info.json")
    for im, lst in sorted(info.items()):
        ids = [k for k, e in enumerate(lst) if e["visib_fract"] > 0.3]
        if len(ids) >= n:
            return im, ids
    raise AssertionError("fixture has no image with enough visible fruit")


def _first_visible(ds):
    im, ids = _visible(ds, 1)
    return im, ids[0]


# ---------------------------------------------------------------- corruption helpers (each returns nothing)


def c_delete_mask(ds):
    (ds / S0 / "mask" / "000000_000000.png").unlink()


def c_swap_masks(ds):
    im, (a, b) = _visible(ds, 2)[0], _visible(ds, 2)[1][:2]
    for sub in ("mask", "mask_visib"):
        pa, pb = ds / S0 / sub / f"{im:06d}_{a:06d}.png", ds / S0 / sub / f"{im:06d}_{b:06d}.png"
        ta, tb = pa.read_bytes(), pb.read_bytes()
        pa.write_bytes(tb)
        pb.write_bytes(ta)


def c_translation_in_metres(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt.json", lambda d: d[str(im)][g].update(cam_t_m2c=[x / 1000 for x in d[str(im)][g]["cam_t_m2c"]]))


def c_transposed_rotation(ds):
    im, g = _first_visible(ds)

    def fn(d):
        R = np.array(d[str(im)][g]["cam_R_m2c"]).reshape(3, 3)
        d[str(im)][g]["cam_R_m2c"] = R.T.ravel().tolist()

    _edit_json(ds / S0 / "scene_gt.json", fn)


def c_wrong_depth_scale(ds):
    _edit_json(ds / S0 / "scene_camera.json", lambda d: d["0"].update(depth_scale=1.0))


def c_truncated_json(ds):
    p = ds / S0 / "scene_gt.json"
    p.write_text(p.read_text()[: len(p.read_text()) // 2])


def c_rgb_wrong_size(ds):
    p = ds / S0 / "rgb" / "000000.png"
    im = cv2.imread(str(p))
    cv2.imwrite(str(p), cv2.resize(im, (64, 48)))


def c_off_by_one_bbox(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt_info.json", lambda d: d[str(im)][g]["bbox_visib"].__setitem__(2, d[str(im)][g]["bbox_visib"][2] + 1))


def c_stale_visib_fract(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt_info.json", lambda d: d[str(im)][g].update(visib_fract=d[str(im)][g]["visib_fract"] * 0.5))


def c_coco_wrong_image(ds):
    def fn(d):
        a = next(a for a in d["annotations"] if a["image_id"] == 0)
        a["image_id"] = 1

    _edit_json(ds / S0 / "scene_gt_coco.json", fn)


def c_missing_model(ds):
    (ds / "models" / "obj_000001.ply").unlink()


def c_mask_grey_values(ds):
    p = ds / S0 / "mask" / "000000_000000.png"
    m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    m[m > 0] = 128
    m[0, 0] = 128
    cv2.imwrite(str(p), m)


def c_depth_8bit(ds):
    p = ds / S0 / "depth" / "000000.png"
    d = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(p), (d // 256).astype(np.uint8))


def c_visib_outside_mask(ds):
    p = ds / S0 / "mask_visib" / "000000_000000.png"
    m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    mm = cv2.imread(str(ds / S0 / "mask" / "000000_000000.png"), cv2.IMREAD_UNCHANGED)
    ys, xs = np.nonzero(mm == 0)
    m[ys[0], xs[0]] = 255
    cv2.imwrite(str(p), m)


def c_scaled_rotation(ds):
    _edit_json(ds / S0 / "scene_gt.json", lambda d: d["0"][0].update(cam_R_m2c=[1.1 * x for x in d["0"][0]["cam_R_m2c"]]))


def c_unknown_obj_id(ds):
    _edit_json(ds / S0 / "scene_gt.json", lambda d: d["0"][0].update(obj_id=7))


def c_image_missing_from_camera(ds):
    _edit_json(ds / S0 / "scene_camera.json", lambda d: d.pop("1"))


def c_gt_info_short_list(ds):
    _edit_json(ds / S0 / "scene_gt_info.json", lambda d: d["0"].pop())


def c_valid_poses_flag(ds):
    p = ds / S0 / "valid_poses.txt"
    lines = p.read_text().splitlines()
    toks = lines[1].split()
    toks[1] = "0" if toks[1] == "1" else "1"
    lines[1] = " ".join(toks)
    p.write_text("\n".join(lines) + "\n")


def c_models_info_diameter(ds):
    _edit_json(ds / "models" / "models_info.json", lambda d: d["1"].update(diameter=d["1"]["diameter"] * 1.2))


def c_camera_json_size(ds):
    _edit_json(ds / "camera.json", lambda d: d.update(height=d["height"] + 10))


def c_stray_mask(ds):
    shutil.copy(ds / S0 / "mask" / "000000_000000.png", ds / S0 / "mask" / "000000_000099.png")


def c_targets_count(ds):
    _edit_json(ds / "test_targets_bop19.json", lambda d: d[0].update(inst_count=d[0]["inst_count"] + 1))


def c_coco_segmentation(ds):
    def fn(d):
        a = d["annotations"][0]
        a["segmentation"]["counts"][0] += 1
        a["segmentation"]["counts"][1] -= 1

    _edit_json(ds / S0 / "scene_gt_coco.json", fn)


def c_px_count_valid(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt_info.json", lambda d: d[str(im)][g].update(px_count_valid=d[str(im)][g]["px_count_valid"] + 3))


def c_behind_camera(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt.json", lambda d: d[str(im)][g]["cam_t_m2c"].__setitem__(2, -d[str(im)][g]["cam_t_m2c"][2]))


def c_summary(ds):
    _edit_json(ds / "test" / "valid_poses_summary.json", lambda d: d["1"].update(instances=d["1"]["instances"] + 1))


def c_camera_moved(ds):
    _edit_json(ds / S0 / "scene_camera.json", lambda d: d["1"]["cam_t_w2c"].__setitem__(0, d["1"]["cam_t_w2c"][0] + 20.0))


def c_delete_depth(ds):
    (ds / S0 / "depth" / "000001.png").unlink()


def c_truncated_png(ds):
    p = ds / S0 / "mask_visib" / "000001_000000.png"
    p.write_bytes(p.read_bytes()[:40])


def c_pose_shifted(ds):
    im, g = _first_visible(ds)
    _edit_json(ds / S0 / "scene_gt.json", lambda d: d[str(im)][g]["cam_t_m2c"].__setitem__(0, d[str(im)][g]["cam_t_m2c"][0] + 40.0))


CATALOGUE = [
    # (corruption, file the finding names (substring), message (substring))
    (c_delete_mask, "mask/000000_000000.png", "mask of gt 0 is missing"),
    (c_swap_masks, "scene_gt_info.json", "px_count_visib is"),
    (c_translation_in_metres, "scene_gt.json", "metres instead of mm"),
    (c_transposed_rotation, "scene_camera.json", "moves"),
    (c_wrong_depth_scale, "depth/000000.png", "depth at visible pixels differs"),
    (c_truncated_json, "scene_gt.json", "not valid JSON"),
    (c_rgb_wrong_size, "rgb/000000.png", "differs from camera.json"),
    (c_off_by_one_bbox, "scene_gt_info.json", "bbox_visib is"),
    (c_stale_visib_fract, "scene_gt_info.json", "visib_fract is"),
    (c_coco_wrong_image, "scene_gt_coco.json", "annotations but"),
    (c_missing_model, "models/obj_000001.ply", "file not found"),
    (c_mask_grey_values, "mask/000000_000000.png", "mask values must be 0 or 255"),
    (c_depth_8bit, "depth/000000.png", "16-bit"),
    (c_visib_outside_mask, "mask_visib/000000_000000.png", "mask_visib is not inside mask"),
    (c_scaled_rotation, "scene_gt.json", "not a rotation"),
    (c_unknown_obj_id, "scene_gt.json", "obj_id 7 is not in models_info.json"),
    (c_image_missing_from_camera, "scene_camera.json", "of scene_gt.json are missing"),
    (c_gt_info_short_list, "scene_gt_info.json", "entries but scene_gt.json has"),
    (c_valid_poses_flag, "valid_poses.txt", "flags"),
    (c_models_info_diameter, "models/models_info.json", "diameter is"),
    (c_camera_json_size, "rgb/000000.png", "differs from camera.json"),
    (c_stray_mask, "mask/000000_000099.png", "stray file"),
    (c_targets_count, "test_targets_bop19.json", "inst_count"),
    (c_coco_segmentation, "scene_gt_coco.json", "does not decode to mask_visib"),
    (c_px_count_valid, "scene_gt_info.json", "px_count_valid is"),
    (c_behind_camera, "scene_gt.json", "behind the camera"),
    (c_summary, "valid_poses_summary.json", "instances"),
    (c_camera_moved, "scene_camera.json", "moves"),
    (c_delete_depth, "depth/000001.png", "depth image is missing"),
    (c_truncated_png, "mask_visib/000001_000000.png", "not a readable PNG"),
    (c_pose_shifted, "mask/", "projected model points"),
]


def test_clean_dataset_has_no_findings(clean, capsys):
    assert main(["validate", str(clean)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("0 errors, 0 warnings in 2 scenes, 6 images")
    rep = validate_dataset(clean, workers=2)
    assert rep.findings == [] and rep.images_checked == 6 and rep.instances_checked > 0


@pytest.mark.slow
@pytest.mark.parametrize("corrupt,file,message", CATALOGUE, ids=[c[0].__name__[2:] for c in CATALOGUE])
def test_corruption_is_found(ds, capsys, corrupt, file, message):
    corrupt(ds)
    rc = main(["validate", str(ds)])
    cap = capsys.readouterr()
    assert rc == 1, cap.out
    assert "Traceback" not in cap.out + cap.err
    hits = [ln for ln in cap.out.splitlines() if ln.startswith("error") and file in ln and message in ln]
    assert hits, f"expected '{message}' on {file}; got:\n{cap.out}"


def test_json_output_and_sample(ds, capsys):
    c_delete_mask(ds)
    assert main(["validate", str(ds), "--json", "--sample", "1"]) == 1
    rep = json.loads(capsys.readouterr().out)
    # --sample 1: one image in each of the 2 scenes; the deleted mask is found by the file check anyway
    assert rep["images_checked"] == 2 and rep["images"] == 6 and rep["scenes"] == 2
    assert {"file": f"{S0}/mask/000000_000000.png", "severity": "error", "message": "mask of gt 0 is missing"} \
        in rep["findings"]
    assert rep["errors"] == sum(f["severity"] == "error" for f in rep["findings"]) >= 1
    assert rep["warnings"] == sum(f["severity"] == "warning" for f in rep["findings"])


def test_warnings_do_not_fail(ds, capsys):
    _edit_json(ds / S0 / "scene_camera.json", lambda d: d["0"]["cam_K"].__setitem__(0, d["0"]["cam_K"][0] + 1e-3))
    (ds / S0 / "scene_gt_coco.json").unlink()
    rc = main(["validate", str(ds)])
    lines = capsys.readouterr().out.splitlines()
    assert rc == 0
    assert sorted(lines[:-1]) == sorted([
        f"warning  {S0}/scene_camera.json  image 0: cam_K differs from camera.json",
        f"warning  {S0}/scene_gt_coco.json  scene_gt_coco.json is missing (optional; make it with calc_gt_coco)"])
    assert lines[-1].startswith("0 errors, 2 warnings in 2 scenes, 6 images")


@pytest.mark.parametrize("argv", [["validate", "/nonexistent/ds"], ["validate", "{ds}", "--split", "nope"],
                                  ["stats", "/nonexistent/ds"], ["stats", "{ds}", "--split", "nope"],
                                  ["validate", "{ds}", "--sample", "0"]])
def test_cannot_run_exit_2(ds, capsys, argv):
    rc = main([a.replace("{ds}", str(ds)) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("hwangmod: error:") and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_stats_against_independent_counts(clean, tmp_path, capsys):
    st = dataset_stats(clean)["test"]
    n_img, per = 0, {1: [], 2: []}
    seen = {1: 0, 2: 0}
    dists = {1: [], 2: []}
    for sd in sorted((clean / "test").iterdir()):
        if not sd.is_dir():
            continue
        gt = json.loads((sd / "scene_gt.json").read_text())
        info = json.loads((sd / "scene_gt_info.json").read_text())
        for k in gt:
            n_img += 1
            for o in (1, 2):
                vf = [i["visib_fract"] for g, i in zip(gt[k], info[k]) if g["obj_id"] == o]
                per[o] += vf
                seen[o] += any(v > 0 for v in vf)
                dists[o] += [float(np.linalg.norm(g["cam_t_m2c"])) for g in gt[k] if g["obj_id"] == o]
    assert st["images"] == n_img == 6 and st["scenes"] == 2
    for o, name in ((1, "ripe"), (2, "unripe")):
        c = st["classes"][name]
        vf = np.array(per[o])
        assert c["instances"] == len(vf)
        assert c["images"] == seen[o]
        assert c["hidden_instances"] == int(np.sum(vf == 0))
        b = c["occlusion_bands"]
        assert b["hidden"] + b["<0.1"] + b["0.1-0.5"] + b["0.5-0.9"] + b[">=0.9"] == len(vf)
        assert b[">=0.9"] == int(np.sum(vf >= 0.9)) and b["<0.1"] == int(np.sum((vf > 0) & (vf < 0.1)))
        assert abs(c["instances_per_image"] - len(vf) / n_img) < 1e-12
        assert sum(c["visib_hist"]["counts"]) == int(np.sum(vf > 0))
        d = np.sort(dists[o])
        # p50 is the centre of the 5 mm bin holding the ceil(n/2)-th smallest distance
        assert abs(c["distance_mm"]["p50"] - d[int(np.ceil(0.5 * len(d))) - 1]) <= 2.5 + 1e-9
        # 300 mm is a bin edge, so the share is exact; no distance sits on the edge, so < and <= agree
        assert not np.any(d == HARVEST_RANGE_MM) and HARVEST_RANGE_MM == 300.0
        assert c["distance_mm"]["harvest_share"] == pytest.approx(np.mean(d <= 300.0), abs=1e-12)
        assert 0 < np.mean(d <= 300.0) < 1 or len(d) < 3, "fixture should straddle the harvest range"
    assert main(["stats", str(clean), "--json", "--plots", str(tmp_path / "plots")]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["test"]["classes"]["ripe"]["instances"] == st["classes"]["ripe"]["instances"]
    assert (tmp_path / "plots" / "test_stats.png").stat().st_size > 10_000
    assert main(["stats", str(clean)]) == 0
    table = capsys.readouterr().out
    assert "ripe" in table and "unripe" in table and "inst/img" in table


def test_hist_quantiles_and_share_against_numpy():
    rng = np.random.default_rng(3)
    v = rng.uniform(100.0, 700.0, 1001)
    h = Hist(0.0, 10000.0, 5.0)
    h.add(v[:500])
    h.add(v[500:])
    assert h.n == 1001 and h.sum == pytest.approx(v.sum())
    s = np.sort(v)
    for q in (0.05, 0.5, 0.95):
        exact = s[int(np.ceil(q * len(s))) - 1]  # the value whose bin the quantile reports
        assert abs(h.quantile(q) - exact) <= 2.5 + 1e-9
        assert h.quantile(q) % 5.0 == pytest.approx(2.5)  # a bin centre
    assert h.share_below(300.0) == pytest.approx(np.mean(v < 300.0), abs=1e-12)
    assert Hist(0.0, 10.0, 1.0).quantile(0.5) is None and Hist(0.0, 10.0, 1.0).share_below(5.0) is None


def test_select_splits(clean, tmp_path):
    from hwangmod.bop.layout import DatasetLayout
    from hwangmod.errors import HwangmodError

    assert DatasetLayout(clean).select_splits() == ["test"] == DatasetLayout(clean).select_splits(["test"])
    with pytest.raises(HwangmodError, match="split 'nope' not found \\(have: test\\)"):
        DatasetLayout(clean).select_splits(["test", "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(HwangmodError, match="no split"):
        DatasetLayout(tmp_path / "empty").select_splits()
    with pytest.raises(HwangmodError, match="dataset folder not found"):
        DatasetLayout(tmp_path / "missing").select_splits()
