"""Rendering end to end (tiny images, few samples): geometry oracle, annotation rules, determinism."""

import json

import cv2
import numpy as np
import pytest
import trimesh
from pycocotools import mask as cocomask

from conftest import label_bytes, needs_bpy, write_job
from hwangmod.bop import images, jsonio, layout, valid_poses
from hwangmod.bop.ply import MeshData, read_ply_strict, write_bop_ply
from hwangmod.cli import main
from hwangmod.core.geometry import intrinsics, look_at, project
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job
from hwangmod.scene.assets import SceneAssets, Shape

CYCLES_MARKS = (needs_bpy, pytest.mark.render, pytest.mark.slow)


def cycles(test):
    """The test renders with Cycles: it needs bpy (the render extra) and takes seconds to minutes."""
    for mark in CYCLES_MARKS:
        test = mark(test)
    return test


CFG = {"width": 160, "height": 120, "samples": 8, "adaptive_threshold": 0.0, "denoiser": "none", "light_bounces": 2,
       "threads": 0, "filter_width": 0.01, "depth_scale": 0.1}


def _sphere_spec(K, W, H, R_w2c, t_w2c):
    return {
        "image": {"width": W, "height": H, "K": K},
        "fruits": [{"obj_id": 1, "R": np.eye(3), "t": np.zeros(3),
                    "appearance": {"hue_shift": 0.0, "value_scale": 1.0, "roughness": 0.5, "bump": 0.0}}],
        "occluders": [],
        "lights": {"sun": {"elevation_deg": 45.0, "azimuth_deg": 30.0, "strength": 3.0, "temperature_k": 5500,
                           "color": [1, 1, 1]}, "sky_strength": 0.5, "points": []},
        "background": {"kind": "sky"},
        "views": [{"R_w2c": R_w2c, "t_w2c": t_w2c, "cycles_seed": 3}],
    }


def _sphere_scene(tmp_path, r=25.0):
    """A sphere of radius r (mm) at the world origin, seen off-axis by a camera with an off-centre principal
    point; -> (assets, K, W, H, R, t)."""
    ico = trimesh.creation.icosphere(subdivisions=6, radius=r)
    write_bop_ply(tmp_path / "sphere.ply", MeshData(np.asarray(ico.vertices), np.asarray(ico.faces), None))
    assets = SceneAssets({1: Shape.load(tmp_path / "sphere.ply")}, {})
    W, H = CFG["width"], CFG["height"]
    K = intrinsics(150.0, 150.0, (W - 1) / 2 + 7.0, (H - 1) / 2 - 4.0)  # off-centre principal point
    R, t = look_at(np.array([40.0, -230.0, 120.0]), [10.0, 0, 0])
    return assets, K, W, H, R, t


def _analytic_sphere(K, W, H, R, t, r):
    """Ray-sphere intersection through every pixel centre (OpenCV) -> (hit mask, planar depth, chord/2)."""
    c = R @ np.zeros(3) + t  # sphere centre in the camera frame
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    a = (d * d).sum(-1)
    b = -2 * (d * c).sum(-1)
    disc = b * b - 4 * a * (c @ c - r * r)
    z_true = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)  # ray parameter = planar z (d has z = 1)
    return disc >= 0, z_true, np.sqrt(np.maximum(disc, 0)) / np.sqrt(a) / 2


@pytest.mark.parametrize("engine", ["raster", pytest.param("cycles", marks=CYCLES_MARKS)])
def test_sphere_depth_and_silhouette_match_geometry(tmp_path, engine):
    """Both engines against the analytic sphere (icosphere facets lie up to ~0.1 mm inside it)."""
    from hwangmod.core.raster import rasterize

    if engine == "cycles":
        from hwangmod.render.blender import BlenderRenderer as Engine
    else:
        from hwangmod.render.raster_engine import RasterEngine as Engine
    r = 25.0
    assets, K, W, H, R, t = _sphere_scene(tmp_path, r)
    p = Engine(CFG)
    p.build(_sphere_spec(K, W, H, R, t), assets)
    passes = p.render_view({"R_w2c": R, "t_w2c": t, "cycles_seed": 3})
    hit, z_true, half_chord = _analytic_sphere(K, W, H, R, t, r)
    vis = passes["index"] == 1
    iou = (vis & hit).sum() / (vis | hit).sum()
    assert iou > 0.97, iou
    interior = hit & vis & (half_chord > 0.15 * r)  # away from the limb, where a pixel sees a slope
    err = np.abs(passes["depth_mm"][interior] - z_true[interior])
    assert interior.sum() > 500 and np.median(err) < 0.2 and err.max() < 1.0
    assert (passes["depth_mm"][passes["index"] == 0] == 0).all()  # no surface, no depth
    assert passes["rgb"].shape == (H, W, 3) and passes["rgb"].dtype == np.uint8
    if engine == "cycles":
        # the amodal rasteriser reproduces the render's index pass exactly (same pixel-centre convention)
        m = assets.models[1].mesh
        _, idx = rasterize(K, W, H, [(m.vertices @ R.T + t, m.faces)])
        assert (idx == 1).sum() == vis.sum() and ((idx == 1) != vis).sum() <= 2
        assert passes["rgb"][vis].std() > 3  # lit: shading varies over the sphere


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("render")
    job = write_job(d, scenes=2, views=2)
    summ = render_job(job, progress=False)
    return d, load_job(job), summ


def _xywh(mask):
    """BOP box of a mask from its pixel coordinates (w = xmax - xmin), written here independently of gt_info."""
    ys, xs = np.nonzero(mask)
    if not xs.size:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def _scene_files(root):
    return {p.relative_to(root): label_bytes(p) for p in sorted(root.rglob("*"))
            if p.is_file() and ".hwangmod" not in p.parts and (p.suffix == ".json" or p.parent.name in ("mask", "mask_visib", "depth") or p.suffix == ".txt")}


@cycles
def test_dataset_layout_and_annotations(dataset):
    d, job, summ = dataset
    root = job.out
    assert summ.scenes_done == 2 and summ.images == 4
    dl = layout.DatasetLayout(root)
    assert dl.splits() == ["train_pbr"] and dl.scene_ids("train_pbr") == [0, 1]
    cam = jsonio.load_camera(dl.camera)
    models = {o: read_ply_strict(dl.model(o)) for o in (1, 2)}
    partial = hidden = 0
    for sid in (0, 1):
        sl = dl.scene("train_pbr", sid)
        sc, sg, si = (jsonio.load_scene_camera(sl.scene_camera), jsonio.load_scene_gt(sl.scene_gt),
                      jsonio.load_scene_gt_info(sl.scene_gt_info))
        coco = json.loads(sl.scene_gt_coco.read_text())
        anns = {(a["image_id"], a["category_id"], a["area"]): a for a in coco["annotations"]}
        obj_ids, flags = valid_poses.read_valid_poses(sl.valid_poses)
        for im_id in sg:
            K = sc[im_id]["cam_K"]
            depth = images.load_depth(sl.depth(im_id), sc[im_id]["depth_scale"])
            assert images.load_rgb(sl.rgb(im_id)).shape == (cam["height"], cam["width"], 3)
            for gt_id, (g, info) in enumerate(zip(sg[im_id], si[im_id])):
                mask = images.load_mask(sl.mask(im_id, gt_id))
                visib = images.load_mask(sl.mask_visib(im_id, gt_id))
                assert not (visib & ~mask).any()  # mask_visib within mask
                assert info["px_count_visib"] == visib.sum() and info["bbox_visib"] == _xywh(visib)
                if info["px_count_visib"]:
                    # projected model vertices that land in the image fall inside the amodal mask
                    uv, z = project(K, g["cam_R_m2c"], g["cam_t_m2c"], models[g["obj_id"]].vertices)
                    px = np.round(uv).astype(int)
                    # away from the border, where a limb can graze a pixel row without covering its centre
                    ok = (px[:, 0] >= 1) & (px[:, 0] < cam["width"] - 1) & (px[:, 1] >= 1) & (px[:, 1] < cam["height"] - 1)
                    grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # rounding: +-1 px
                    assert grown[px[ok, 1], px[ok, 0]].all()
                    # in-image part of bbox_obj matches the mask
                    bx = info["bbox_obj"]
                    mb = _xywh(mask)
                    assert bx[0] <= mb[0] and bx[1] <= mb[1] and bx[0] + bx[2] >= mb[0] + mb[2]
                    a = anns[(im_id, g["obj_id"], int(visib.sum()))]
                    rle = cocomask.frPyObjects(a["segmentation"], *a["segmentation"]["size"])
                    np.testing.assert_array_equal(cocomask.decode(rle).astype(bool), visib)
                    assert np.abs(depth[visib] - _render_depth(K, g, models, cam)[visib]).max() < 2.0
                partial += 0 < info["visib_fract"] < 1
                hidden += info["visib_fract"] == 0
            vis_cls = {o: any(g["obj_id"] == o and i["visib_fract"] > 0 for g, i in zip(sg[im_id], si[im_id]))
                       for o in obj_ids}
            assert flags[im_id] == [int(vis_cls[o]) for o in obj_ids]
    assert partial > 0  # leaves and other fruit really occlude
    summary = jsonio.load_json(root / "train_pbr" / "valid_poses_summary.json", keys_to_int=True)
    assert summary[1]["instances"] + summary[2]["instances"] == sum(
        len(v) for s in (0, 1) for v in jsonio.load_scene_gt(dl.scene("train_pbr", s).scene_gt).values())
    assert summary[1]["hidden_instances"] + summary[2]["hidden_instances"] == hidden


def _render_depth(K, g, models, cam):
    from hwangmod.core.raster import rasterize

    m = models[g["obj_id"]]
    d, _ = rasterize(K, cam["width"], cam["height"], [(m.vertices @ g["cam_R_m2c"].T + g["cam_t_m2c"], m.faces)])
    return d


@cycles
def test_same_job_twice_is_byte_identical(dataset, tmp_path):
    d, job, _ = dataset
    job2 = load_job(job.path, out=tmp_path / "again")
    render_job(job2, progress=False)
    a, b = _scene_files(job.out), _scene_files(job2.out)
    assert a.keys() == b.keys() and len(a) > 20
    assert [k for k in a if a[k] != b[k]] == []


@cycles
def test_resume_skips_complete_scenes(dataset):
    d, job, _ = dataset
    summ = render_job(job, progress=False)
    assert summ.scenes_done == 0 and summ.scenes_skipped == 2


def test_depth_noise_option(tmp_path):
    """The [depth_noise] option writes a second, noisy depth image (the raster engine: no bpy needed)."""
    job = write_job(tmp_path, scenes=1, views=1, width=96, height=72, samples=2,
                    extra='engine = "raster"\n[depth_noise]\nenabled = true')
    render_job(job, progress=False)
    sl = layout.DatasetLayout(load_job(job).out).scene("train_pbr", 0)
    exact = images.load_depth(sl.depth(0), 0.1)
    noisy = images.load_depth(sl.depth(0, noisy=True), 0.1)
    both = (exact > 0) & (noisy > 0)
    assert both.sum() > 100 and (noisy == 0).sum() > (exact == 0).sum()  # holes at edges
    assert 0 < np.abs(noisy[both] - exact[both]).mean() < 30


@pytest.mark.parametrize("mutate, match", [
    (lambda t: t.replace('scenes = 2', 'scenes = 0'), "job.scenes"),
    (lambda t: t.replace('width = 128', 'width = 0'), "render.width"),
    (lambda t: t.replace('samples = 4', 'samples = 4\nbogus = 1'), "render.bogus"),
    (lambda t: t.replace('samples = 4', 'samples = "many"'), "render.samples"),
    (lambda t: t.replace('meshes/models', 'meshes/nowhere'), "job.models"),
])
def test_bad_job_one_line_exit_2(tmp_path, capsys, mutate, match):
    p = write_job(tmp_path)
    p.write_text(mutate(p.read_text()))
    assert main(["render", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and "job.toml" in err
    assert not (tmp_path / "out-job").exists()


def test_bad_preset_and_output(tmp_path, capsys):
    preset = tmp_path / "p.toml"
    preset.write_text('[fruit]\nclasses = ["ripe", "lemon"]\n')
    p = write_job(tmp_path)
    text = p.read_text()
    scene_line = next(line for line in text.splitlines() if line.startswith("scene ="))
    p.write_text(text.replace(scene_line, f'scene = "{preset}"'))
    assert main(["render", str(p), "--no-progress"]) == 2
    assert "unknown class 'lemon'" in capsys.readouterr().err
    p = write_job(tmp_path, name="ro")
    (tmp_path / "afile").write_text("a file where the output folder should be")  # unwritable even for root
    target = tmp_path / "afile" / "ds"
    assert main(["render", str(p), "--out", str(target), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and len(err.strip().splitlines()) == 1
    assert main(["render", str(p), "--scenes", "0"]) == 2


@cycles
def test_cycles_dataset_validates_clean(dataset, capsys):
    """The independent validator (projection, depth at the GT pose, recomputed gt_info, COCO) finds nothing."""
    d, job, summ = dataset
    assert main(["validate", str(job.out)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [out[-1]] and out[-1].startswith("0 errors, 0 warnings"), out


@cycles
def test_raster_engine_matches_cycles_labels(dataset, tmp_path):
    """The bpy-free raster engine writes the same annotations as Cycles (same spec, same pixel centres)."""
    d, job, summ = dataset
    text = (d / "job.toml").read_text().replace("[render]\n", '[render]\nengine = "raster"\n')
    text = text.replace(str(d / "out-job"), str(tmp_path / "raster"))
    (tmp_path / "job.toml").write_text(text)
    render_job(tmp_path / "job.toml", progress=False)
    a, b = job.out / "train_pbr", tmp_path / "raster" / "train_pbr"
    for f in ("scene_gt.json", "scene_camera.json"):
        assert (a / "000000" / f).read_bytes() == (b / "000000" / f).read_bytes()
    ia = jsonio.load_scene_gt_info(a / "000000" / "scene_gt_info.json")
    ib = jsonio.load_scene_gt_info(b / "000000" / "scene_gt_info.json")
    for im in ia:
        for x, y in zip(ia[im], ib[im]):
            assert x["px_count_all"] == y["px_count_all"] and abs(x["px_count_visib"] - y["px_count_visib"]) <= 3
