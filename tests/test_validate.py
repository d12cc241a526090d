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

from conftest import REPO, write_job
from hwangmod.bop import jsonio
from hwangmod.cli import main
from hwangmod.core.classes import HARVEST_RANGE_MM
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


# ---------------------------------------------------------------- pixel rules against the re-rasterised model
# Each of these keeps every JSON file consistent with the damaged masks (scene_gt_coco.json is removed: a
# warning), so only the rule it is written for can see it.


def _masks(ds, im, g):
    rd = lambda sub: cv2.imread(str(ds / S0 / sub / f"{im:06d}_{g:06d}.png"), cv2.IMREAD_UNCHANGED) > 0  # noqa: E731
    return rd("mask"), rd("mask_visib")


def _box(m):
    ys, xs = np.nonzero(m)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())] if len(xs) else [-1] * 4


def _rewrite(ds, im, g, mask=None, visib=None, px_all_delta=0):
    """Write new masks of (im, g) and the gt_info entry they imply (computed here with numpy); -> the
    damaged file, which the finding must name."""
    old_m, old_v = _masks(ds, im, g)
    m, v = (old_m if mask is None else mask), (old_v if visib is None else visib)
    for sub, a in (("mask", m), ("mask_visib", v)):
        cv2.imwrite(str(ds / S0 / sub / f"{im:06d}_{g:06d}.png"), a.astype(np.uint8) * 255)
    depth = cv2.imread(str(ds / S0 / "depth" / f"{im:06d}.png"), cv2.IMREAD_UNCHANGED)

    def fn(d):
        e = d[str(im)][g]
        e["px_count_all"] += int(m.sum()) - int(old_m.sum()) + px_all_delta
        e.update(px_count_visib=int(v.sum()), px_count_valid=int((m & (depth > 0)).sum()), bbox_visib=_box(v),
                 visib_fract=int(v.sum()) / e["px_count_all"])
        if mask is not None:
            e["bbox_obj"] = _box(m)

    _edit_json(ds / S0 / "scene_gt_info.json", fn)
    (ds / S0 / "scene_gt_coco.json").unlink(missing_ok=True)
    if px_all_delta:
        return f"{S0}/scene_gt_info.json"
    return f"{S0}/{'mask' if mask is not None else 'mask_visib'}/{im:06d}_{g:06d}.png"


def _interior(ds, min_visib=0.5):
    """(im, gt) of a well visible instance whose mask is at least 4 px clear of the image border."""
    info = jsonio.load_scene_gt_info(ds / S0 / "scene_gt_info.json")
    for im, lst in sorted(info.items()):
        for g, e in enumerate(lst):
            m, _ = _masks(ds, im, g)
            x, y, w, h = e["bbox_obj"]
            if e["visib_fract"] > min_visib and x >= 4 and y >= 4 and x + w < m.shape[1] - 4 and y + h < m.shape[0] - 4:
                return im, g
    raise AssertionError("fixture has no well visible instance clear of the border")


def c_amodal_dilated(ds):
    im, g = _interior(ds)
    m, _ = _masks(ds, im, g)
    return _rewrite(ds, im, g, mask=cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)


def c_visib_shrunken(ds):
    im, g = _interior(ds)
    _, v = _masks(ds, im, g)
    return _rewrite(ds, im, g, visib=cv2.erode(v.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)


def c_visib_overlap(ds):
    """Pixels where instance a hides instance b are also marked visible for b (b's mask_visib ⊆ mask holds)."""
    info = jsonio.load_scene_gt_info(ds / S0 / "scene_gt_info.json")
    for im, lst in sorted(info.items()):
        for a in range(len(lst)):
            for b in range(len(lst)):
                ma, va = _masks(ds, im, a)
                mb, vb = _masks(ds, im, b)
                if a != b and np.count_nonzero(mb & va) >= 5:
                    return _rewrite(ds, im, b, visib=vb | (mb & va))
    raise AssertionError("fixture has no occluding pair of fruit")


def c_visib_occluded(ds):
    """Leaf-occluded pixels of a fruit (no instance sees them) marked visible: 10-40 % of the new mask."""
    info = jsonio.load_scene_gt_info(ds / S0 / "scene_gt_info.json")
    for im, lst in sorted(info.items()):
        seen = np.logical_or.reduce([_masks(ds, im, g)[1] for g in range(len(lst))])
        for g in range(len(lst)):
            m, v = _masks(ds, im, g)
            hidden = m & ~seen
            if v.sum() >= 30 and 0.1 <= hidden.sum() / (v.sum() + hidden.sum()) <= 0.4:
                return _rewrite(ds, im, g, visib=v | hidden)
    raise AssertionError("fixture has no partly leaf-occluded fruit")


def c_px_count_all_border(ds):
    """px_count_all of a mask cut by the image border counted in the image only (visib_fract inflated)."""
    info = jsonio.load_scene_gt_info(ds / S0 / "scene_gt_info.json")
    for im, lst in sorted(info.items()):
        for g, e in enumerate(lst):
            m, v = _masks(ds, im, g)
            if v.any() and e["px_count_all"] >= m.sum() + 5:
                return _rewrite(ds, im, g, px_all_delta=int(m.sum()) - e["px_count_all"])
    raise AssertionError("fixture has no visible instance cut by the border")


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
    (c_amodal_dilated, "mask/", "mask differs from the model re-rasterised at the GT pose"),
    (c_visib_shrunken, "mask_visib/", "mask_visib too small"),
    (c_visib_overlap, "mask_visib/", "visible pixels are also visible in 0000"),
    (c_visib_occluded, "mask_visib/", "have the model's depth within"),
    (c_px_count_all_border, "scene_gt_info.json", "beyond the image border"),
]


def test_clean_dataset_has_no_findings(clean, capsys):
    assert main(["validate", str(clean)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("0 errors, 0 warnings in 2 scenes, 6 images")
    rep = validate_dataset(clean, workers=2)
    assert rep.findings == [] and rep.images_checked == 6 and rep.instances_checked > 0


PRESETS = {  # clean data of every preset and option the pixel rules must accept (the raster engine;
    # test_render.py validates a Cycles dataset)
    "canopy_depth_noise": ("canopy", '[depth_noise]\nenabled = true\n'),
    "single_test_split": ("single", ""),
    "sequence": ("canopy", '[sequence]\nenabled = true\ntrajectory = "row"\n'),
    "depth_test_visibility": ("volume", '[annotate]\nvisibility = "depth_test"\n'),
    "depth_scale_1mm": ("volume", "depth_scale = 1.0\n"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_validates_clean(tmp_path, name):
    scene, extra = PRESETS[name]
    render = 'engine = "raster"\n' + (extra if not extra.startswith("[") else "")
    job = write_job(tmp_path, name, scenes=3, views=2, width=160, height=120, scene=scene, extra=render)
    if extra.startswith("["):
        job.write_text(job.read_text() + extra)
    render_job(job, progress=False)
    rep = validate_dataset(tmp_path / f"out-{name}")
    assert rep.images_checked == 6 and rep.instances_checked > 0
    assert rep.findings == [], [f.line() for f in rep.findings]


def _posed_models(seed, n=6):
    """(uv in a box, z, faces, width, height, verts_cam, K_box) of the repo's models at random poses."""
    from scipy.spatial.transform import Rotation

    from hwangmod.bop.ply import read_ply_strict
    from hwangmod.core.geometry import project_cam, transform

    rng = np.random.default_rng(seed)
    K = np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]])
    out = []
    for k in range(n):
        m = read_ply_strict(REPO / "meshes" / "models" / f"obj_00000{1 + k % 2}.ply", toolkit_types=True)
        R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        t = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(150, 700)])
        vc = transform(R, t, m.vertices)
        uv, z = project_cam(K, vc)
        x0, y0 = int(np.floor(uv[:, 0].min())) - 3, int(np.floor(uv[:, 1].min())) - 2  # uneven margins
        w, h = int(np.ceil(uv[:, 0].max())) + 2 - x0, int(np.ceil(uv[:, 1].max())) + 4 - y0
        Kb = K.copy()
        Kb[0, 2] -= x0
        Kb[1, 2] -= y0
        out.append((uv - (x0, y0), z, np.asarray(m.faces, np.int64), w, h, vc, Kb, m))
    return out


@pytest.mark.parametrize("kernel", ["spans", "zbuffer"])
def test_span_rasteriser_equals_the_project_rasteriser(kernel):
    """validate/spans.py (the validator's numpy oracle) and validate/zbuffer.py (its C twin) against
    hwangmod.core.raster, pixel for pixel, with and without back-face culling; and a box cut through the
    mesh (the canvas border) on each."""
    from hwangmod.core.raster import rasterize
    from hwangmod.validate import spans, zbuffer
    from hwangmod.validate.spans import orientation

    raster_box = {"spans": spans.raster_box, "zbuffer": zbuffer.raster_box}[kernel]
    if kernel == "zbuffer" and zbuffer.load() is None:
        pytest.skip(zbuffer.status())
    for uv, z, f, w, h, vc, Kb, m in _posed_models(5):
        ref, _ = rasterize(Kb, w, h, [(vc, f)])
        o = orientation(m.vertices, f)
        assert o == 1  # the repo's models are closed and wound outward
        for cull in (0, o):
            d = raster_box(uv, z, f, w, h, cull=cull)
            assert np.array_equal(d > 0, ref > 0)
            assert np.abs(d - ref).max() < 1e-9  # mm
        cut = raster_box(uv - (w // 3, h // 4), z, f, w // 2, h // 2, cull=o)
        ref_cut, _ = rasterize(Kb - [[0, 0, w // 3], [0, 0, h // 4], [0, 0, 0]], w // 2, h // 2, [(vc, f)])
        assert np.array_equal(cut > 0, ref_cut > 0) and (cut > 0).any()


def test_zbuffer_falls_back_to_spans_without_a_compiler(monkeypatch):
    """No C compiler: the same pixels from the numpy spans, and status() says why."""
    from hwangmod.validate import spans, zbuffer

    monkeypatch.setattr(zbuffer, "_STATE", {})
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert zbuffer.load() is None and "no C kernel" in zbuffer.status()
    uv, z, f, w, h = _posed_models(2, n=1)[0][:5]
    assert np.array_equal(zbuffer.raster_box(uv, z, f, w, h, cull=1), spans.raster_box(uv, z, f, w, h, cull=1))


def test_span_rasteriser_against_geometry():
    """A square of side 41 px facing the camera covers exactly the 41 x 41 pixel centres of its closed box,
    at its planar depth (both validator rasterisers); an open or inconsistently wound mesh is not culled."""
    from hwangmod.validate import zbuffer
    from hwangmod.validate.spans import orientation, raster_box

    uv = np.array([[2.0, 3.0], [42.0, 3.0], [42.0, 43.0], [2.0, 43.0]])
    z = np.full(4, 500.0)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    for d in (raster_box(uv, z, f, 50, 50), zbuffer.raster_box(uv, z, f, 50, 50)):
        assert (d > 0).sum() == 41 * 41 and np.all(d[3:44, 2:43] == 500.0)
    assert orientation(np.c_[uv, z], f) == 0  # open
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert orientation(tet, tf) == 1 and orientation(tet, tf[:, ::-1]) == -1
    assert orientation(tet, np.r_[tf[:3], tf[3:, ::-1]]) == 0  # one face flipped


@pytest.mark.slow
@pytest.mark.parametrize("corrupt,file,message", CATALOGUE, ids=[c[0].__name__[2:] for c in CATALOGUE])
def test_corruption_is_found(ds, capsys, corrupt, file, message):
    damaged = corrupt(ds)  # the pixel-rule corruptions return the file they damaged
    rc = main(["validate", str(ds)])
    cap = capsys.readouterr()
    assert rc == 1, cap.out
    assert "Traceback" not in cap.out + cap.err
    hits = [ln for ln in cap.out.splitlines() if ln.startswith("error") and file in ln and message in ln]
    assert hits, f"expected '{message}' on {file}; got:\n{cap.out}"
    assert damaged is None or any(damaged in ln for ln in hits), f"expected {damaged} named; got:\n{cap.out}"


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
    from hwangmod.core.errors import HwangmodError

    assert DatasetLayout(clean).select_splits() == ["test"] == DatasetLayout(clean).select_splits(["test"])
    with pytest.raises(HwangmodError, match="split 'nope' not found \\(have: test\\)"):
        DatasetLayout(clean).select_splits(["test", "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(HwangmodError, match="no split"):
        DatasetLayout(tmp_path / "empty").select_splits()
    with pytest.raises(HwangmodError, match="dataset folder not found"):
        DatasetLayout(tmp_path / "missing").select_splits()
