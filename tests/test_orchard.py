"""The procedural citrus tree and the orchard layout: regeneration, structure, no interpenetration, views,
labels, end-to-end renders (raster engine; Cycles marked slow) and bad tree parameters."""

import json

import numpy as np
import pytest
import trimesh
from test_render import cycles

from conftest import REPO, write_job
from hwangmod.bop import jsonio, layout
from hwangmod.cli import main
from hwangmod.farm.job import load_job
from hwangmod.farm.runner import render_job
from hwangmod.scene import tree
from hwangmod.scene.assets import load_assets
from hwangmod.scene.index_pass import OCCLUDER_ID0, fruit_index
from hwangmod.scene.presets import load_preset
from hwangmod.scene.sampler import sample_scene
from hwangmod.scene.spec import load_spec, posed_meshes, save_spec

YOUNG = "orchard_young"  # the cheap orchard preset (one sapling, spaced neighbours); "orchard" is the hedgerow
PARAMS = {"height_mm": 2200.0, "trunk_height_mm": 420.0, "trunk_radius_mm": 45.0, "scaffolds": 4, "crown_ratio": 1.0,
          "leaf_nodes_per_twig_segment": 0.7, "leaf_length_mm": [60.0, 110.0], "leaf_width_ratio": [0.4, 0.5],
          "petiole_mm": [10.0, 15.0]}


def _gen(seed=5, **kw):
    return dict({"kind": "citrus_tree", "version": 1, "seed": seed, "params": PARAMS, "lod": 1.0, "peduncles": [],
                 "drop_leaves": []}, **kw)


@pytest.fixture(scope="module")
def orchard(tmp_path_factory):
    """(job, preset, assets, [spec of scenes 0..5]) of the young orchard preset at 160x120."""
    d = tmp_path_factory.mktemp("orchard")
    job = load_job(write_job(d, scene=YOUNG, width=160, height=120, views=2))
    j = job.job
    assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
    preset = load_preset(j["scene"])
    return job, preset, assets, [sample_scene(preset, job.sampling(), assets, i) for i in range(6)]


def test_regeneration_is_deterministic_and_seeded():
    a = tree.tree_parts(_gen())
    b = tree._tree_parts.__wrapped__(json.dumps(_gen(), sort_keys=True))  # bypass the cache: a fresh build
    for part in ("wood", "leaves"):
        assert np.array_equal(a[part].vertices, b[part].vertices) and np.array_equal(a[part].faces, b[part].faces)
        assert np.array_equal(a[part].colors, b[part].colors)
    c = tree.tree_parts(_gen(seed=6))
    assert len(c["leaves"].vertices) != len(a["leaves"].vertices) or not np.allclose(c["leaves"].vertices,
                                                                                       a["leaves"].vertices)
    # drop_leaves removes exactly those leaves; peduncles add exactly their tubes
    d = tree.tree_parts(_gen(drop_leaves=[0, 3], peduncles=[[0, 0, 1000, 0, 0, 980, 1.6]]))
    assert len(d["leaves"].faces) == len(a["leaves"].faces) - 2 * tree.LEAF_FACES
    lv = tree.leaves(5, PARAMS)
    assert np.array_equal(d["leaves"].vertices[: tree.LEAF_VERTS], lv.verts[1])
    assert len(d["wood"].faces) == len(a["wood"].faces) + 2 * 6


def test_tree_structure():
    sk = tree.skeleton(5, PARAMS)
    trunk = np.flatnonzero(sk.level == 0)
    assert sk.p0[trunk[0], 2] <= 0 < sk.p1[trunk[-1], 2] and np.hypot(*sk.p0[trunk[0], :2]) < 1e-9
    assert abs(sk.p1[trunk[-1], 2] - PARAMS["trunk_height_mm"]) < 1e-6
    child = np.flatnonzero(sk.parent >= 0)
    par = sk.parent[child]
    # chains are connected and radii taper: a child is never thicker than its parent where it starts
    assert np.allclose(sk.p0[child], sk.p1[par])
    assert np.all(sk.r0[child] <= sk.r1[par] + 1e-9) and np.all(sk.r1 <= sk.r0 + 1e-9)
    assert np.all(sk.level[child] >= sk.level[par])
    tw = sk.twigs
    assert len(tw) > 500 and 1.0 <= sk.r1[tw].min() and sk.r0[tw].max() <= 3.0  # twigs a few mm thick
    parts = tree.tree_parts(_gen())
    top = max(parts["leaves"].vertices[:, 2].max(), parts["wood"].vertices[:, 2].max())
    assert 0.85 * PARAMS["height_mm"] < top < 1.25 * PARAMS["height_mm"]
    # every petiole starts within 1 mm of its twig's surface (distance to the axis minus the local radius)
    lv = tree.leaves(5, PARAMS)
    a, b = sk.p0[lv.segment], sk.p1[lv.segment]
    s = np.clip(((lv.base - a) * (b - a)).sum(1) / ((b - a) ** 2).sum(1), 0, 1)
    gap = np.linalg.norm(lv.base - (a + s[:, None] * (b - a)), axis=1) - (sk.r0[lv.segment] + s * (
        sk.r1[lv.segment] - sk.r0[lv.segment]))
    assert np.abs(gap).max() < 1.0
    # the leaf outline: blade + petiole 70..125 mm, width 24..55 mm, a few dozen triangles per leaf
    length = np.linalg.norm(lv.verts[:, -1] - lv.verts[:, 0], axis=1)
    assert 60 < length.min() and length.max() < 130
    width = np.linalg.norm(lv.verts[:, 2:-1:3] - lv.verts[:, 4:-1:3], axis=2).max(1)  # left - right edge
    assert 20 < width.min() and width.max() < 60
    assert 20 <= tree.LEAF_FACES <= 48
    # fronts face the leaf's +Z: the area-weighted normal of every leaf points upward more often than not
    f = tree.leaf_faces()
    n = np.cross(lv.verts[:, f[:, 1]] - lv.verts[:, f[:, 0]], lv.verts[:, f[:, 2]] - lv.verts[:, f[:, 0]]).sum(1)
    assert (n[:, 2] > 0).mean() > 0.7


def _surface_points(mesh, faces, per_face=10, seed=0):
    """Vertices plus random barycentric points of the given faces of a MeshData."""
    rng = np.random.default_rng(seed)
    w = rng.dirichlet([1, 1, 1], (len(faces), per_face))
    tri = mesh.vertices[mesh.faces[faces]]  # (F, 3, 3)
    return np.vstack([np.einsum("fkj,fjd->fkd", w, tri).reshape(-1, 3), tri.reshape(-1, 3)])


def test_no_interpenetration(orchard):
    """Independent of the sampler's hull/probe tests: trimesh ray-containment against each fruit mesh of
    densely sampled wood (all but the fruit's own peduncle), leaf and other-fruit surface points."""
    _, _, assets, specs = orchard
    checked = 0
    for spec in specs:
        wood, leaves = spec["occluders"][0], spec["occluders"][1]
        assert wood["kind"] == "tree_wood" and leaves["kind"] == "tree_leaves"
        wm, lm = assets.occluder_shape(wood).mesh, assets.occluder_shape(leaves).mesh
        peds = np.asarray(wood["generator"]["peduncles"]).reshape(-1, 7)
        assert len(peds) == len(spec["fruits"])
        for gi, f in enumerate(spec["fruits"]):
            shape = assets.models[f["obj_id"]]
            fm = trimesh.Trimesh(shape.mesh.vertices @ f["R"].T + f["t"], shape.mesh.faces, process=False)
            assert fm.is_watertight
            # the peduncle ends on the fruit's top and starts on a twig tip
            assert np.linalg.norm(peds[gi, 3:6] - (f["R"] @ [0, 0, shape.mesh.vertices[:, 2].max()] + f["t"])) < 3.0
            for m, name in ((wm, "wood"), (lm, "leaves")):
                near = np.flatnonzero(np.linalg.norm(m.vertices - f["t"], axis=1) < shape.radius + 60)
                fc = np.unique(np.concatenate([np.flatnonzero(np.isin(m.faces, near).any(1)), [0]]))
                pts = _surface_points(m, fc)
                if name == "wood":  # the fruit's own peduncle touches it by design
                    a, b = peds[gi, :3], peds[gi, 3:6]
                    s = np.clip((pts - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
                    pts = pts[np.linalg.norm(pts - a - s[:, None] * (b - a), axis=1) > peds[gi, 6] + 1.0]
                inside = fm.contains(pts)
                assert not inside.any(), f"{name} enters fruit {gi} of scene {spec['scene_index']}"
                checked += len(pts)
            for gj, g in enumerate(spec["fruits"]):
                if gj != gi:
                    o = assets.models[g["obj_id"]].mesh
                    assert not fm.contains(o.vertices @ g["R"].T + g["t"]).any()
            assert f["t"][2] - shape.radius > 0  # above the ground
    assert checked > 10_000


def test_views_and_label_ids(orchard):
    job, preset, assets, specs = orchard
    for spec in specs:
        kinds = [o["kind"] for o in spec["occluders"]]
        assert kinds.count("tree_wood") == kinds.count("tree_leaves") == kinds.count("ground") == 1
        assert kinds.count("neighbour_wood") == kinds.count("neighbour_leaves") == 4
        assert spec["background"]["kind"] == "sky"
        fr = np.array([f["t"] for f in spec["fruits"]])
        main_r = max(np.abs(assets.occluder_shape(spec["occluders"][1]).mesh.vertices[:, :2]).max(0))
        for o in spec["occluders"]:  # neighbours stand clear of the tree's crown
            if o["kind"] == "neighbour_leaves":
                v = assets.occluder_shape(o).mesh.vertices @ o["R"].T + o["t"]
                assert np.linalg.norm(v[:, :2], axis=1).min() > 0.5 * main_r
        for v in spec["views"]:
            eye = -v["R_w2c"].T @ v["t_w2c"]
            d = np.linalg.norm(fr - eye, axis=1)
            assert ((d >= 199.9) & (d <= 1500.1)).any() and eye[2] > 0 and eye[1] < 0  # in the alley
            # index ids: fruit, the tree's wood and its leaves are distinct and all seen by the rasteriser
            meshes, ids = posed_meshes(spec["fruits"], spec["occluders"], assets, v["R_w2c"], v["t_w2c"])
            from hwangmod.core.raster import rasterize

            _, idx = rasterize(spec["image"]["K"], 160, 120, meshes, ids)
            seen = set(np.unique(idx).tolist())
            assert OCCLUDER_ID0 + 1 in seen and any(fruit_index(g) in seen for g in range(len(fr)))
    assert sum(OCCLUDER_ID0 in set(np.unique(rasterize(s["image"]["K"], 160, 120, *posed_meshes(
        s["fruits"], s["occluders"], assets, s["views"][0]["R_w2c"], s["views"][0]["t_w2c"]))[1]).tolist())
        for s in specs) >= 1  # the wood shows somewhere
    # the spec round-trips through JSON and regenerates the same meshes
    save_spec(job.out.parent / "spec.json", specs[0])
    back = load_spec(job.out.parent / "spec.json")
    for o, p in zip(specs[0]["occluders"], back["occluders"]):
        assert np.array_equal(assets.occluder_shape(o).mesh.vertices, assets.occluder_shape(p).mesh.vertices)


def _orchard_job(tmp_path, engine, W=96, H=72, instanced=False):
    extra = 'engine = "raster"' if engine == "raster" else "threads = 1\nfilter_width = 0.01"
    p = write_job(tmp_path, name=engine, scenes=1, views=1, width=W, height=H, samples=2, scene=YOUNG,
                  extra=extra)
    if instanced:  # the orchard preset with [tree] leaf_instances = true
        preset = tmp_path / "orchard_instanced.toml"
        preset.write_text((REPO / "scenes" / f"{YOUNG}.toml").read_text().replace("[tree]\n", "[tree]\nleaf_instances = true\n"))
        p.write_text(p.read_text().replace(str(REPO / "scenes" / f"{YOUNG}.toml"), str(preset)))
    return p


def test_raster_orchard_job_validates(tmp_path, capsys):
    p = _orchard_job(tmp_path, "raster")
    render_job(p, progress=False)
    assert main(["validate", str(tmp_path / "out-raster")]) == 0
    gt = jsonio.load_scene_gt(tmp_path / "out-raster" / "train_pbr" / "000000" / layout.SCENE_GT)
    assert len(gt[0]) >= 1


def test_instanced_leaves_are_the_merged_leaves():
    """leaf_instances: the merged mesh every numpy consumer sees is exactly base + frame @ prototype per
    leaf (drop_leaves applied), frames are scaled rotations, and the renderer's quaternions are scipy's."""
    from scipy.spatial.transform import Rotation

    from hwangmod.render.vegetation import _quaternions

    g = _gen(leaf_instances=True, drop_leaves=[1, 4])
    inst, col = tree.leaf_instances(g)
    merged = tree.tree_parts(g)["leaves"]
    v = inst.base[:, None] + np.einsum("lij,lvj->lvi", inst.frame, inst.protos[inst.which])
    assert np.allclose(merged.vertices, v.reshape(-1, 3), atol=1e-9)
    plain = tree.leaves(5, PARAMS)
    assert len(inst.which) == len(plain.verts) - 2 and len(inst.protos) == tree.LEAF_PROTOTYPES
    assert np.array_equal(col, np.delete(plain.colors, [1, 4], axis=0))  # same leaves, same colours
    s = np.linalg.norm(inst.frame[:, :, 0], axis=1)
    R = inst.frame / s[:, None, None]
    assert np.allclose(np.einsum("lji,ljk->lik", R, R), np.eye(3), atol=1e-9) and (np.linalg.det(R) > 0).all()
    q = _quaternions(R)
    assert np.allclose(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), R, atol=1e-9)
    # the blades keep each leaf's length (tip distance from the petiole base)
    assert np.allclose(np.linalg.norm(v[:, -1] - inst.base, axis=1),
                       np.linalg.norm(np.delete(plain.verts, [1, 4], axis=0)[:, -1] - inst.base, axis=1), rtol=0.35)


@cycles
@pytest.mark.parametrize("instanced", [False, True], ids=["merged", "instanced_leaves"])
def test_cycles_orchard_labels_equal_raster(tmp_path, instanced):
    pr, pc = _orchard_job(tmp_path, "raster", instanced=instanced), _orchard_job(tmp_path, "cycles", instanced=instanced)
    render_job(pr, progress=False)
    render_job(pc, progress=False)
    a, b = tmp_path / "out-cycles" / "train_pbr" / "000000", tmp_path / "out-raster" / "train_pbr" / "000000"
    assert (a / layout.SCENE_GT).read_bytes() == (b / layout.SCENE_GT).read_bytes()
    ia, ib = jsonio.load_scene_gt_info(a / layout.SCENE_GT_INFO), jsonio.load_scene_gt_info(b / layout.SCENE_GT_INFO)
    for im in ia:
        for x, y in zip(ia[im], ib[im]):
            assert x["px_count_all"] == y["px_count_all"] and abs(x["px_count_visib"] - y["px_count_visib"]) <= 3
    assert sum(y["px_count_visib"] for y in ib[0]) > 0


@cycles
def test_cycles_instanced_leaves_index_equals_raster(tmp_path):
    """Cycles' object index of instanced leaves (prototype pass_index) is the raster engine's, pixel for pixel
    but for a few edge pixels, and the tree's leaves are in view."""
    from hwangmod.render import create_engine

    idx = {}
    for engine in ("raster", "cycles"):
        job = load_job(_orchard_job(tmp_path, engine, instanced=True))
        j = job.job
        assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
        spec = sample_scene(job.preset, job.sampling(), assets, 0)
        assert spec["occluders"][1]["generator"]["leaf_instances"] is True
        e = create_engine(job.render)
        e.build(spec, assets)
        idx[engine] = e.render_view(spec["views"][0])["index"]
        e.close()
    a, b = idx["raster"], idx["cycles"]
    assert (a == b).mean() >= 0.995 and (b == OCCLUDER_ID0 + 1).sum() >= 50


@pytest.mark.parametrize("key,value,match", [
    ("height_mm", "[100.0, 200.0]", "tree.height_mm"),
    ("trunk_height_mm", "[300.0, 1400.0]", "tree.trunk_height_mm"),
    ("scaffolds", "[2, 3.5]", "tree.scaffolds"),
])
def test_bad_tree_parameter_exit_2(tmp_path, capsys, key, value, match):
    text = (REPO / "scenes" / f"{YOUNG}.toml").read_text()
    line = next(x for x in text.splitlines() if x.startswith(key + " ="))
    preset = tmp_path / "bad_orchard.toml"
    preset.write_text(text.replace(line, f"{key} = {value}"))
    p = write_job(tmp_path)
    text = p.read_text()
    scene_line = next(x for x in text.splitlines() if x.startswith("scene ="))
    p.write_text(text.replace(scene_line, f'scene = "{preset}"'))
    assert main(["render", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and "bad_orchard.toml" in err
    assert not (tmp_path / "out-job").exists()


@pytest.mark.slow
def test_hedgerow_preset(tmp_path, capsys):
    """scenes/orchard.toml, the default orchard, a hedgerow (issue 28 item 1): a raster job validates; the main tree's leaf area
    (its mesh's triangles) over the crown's ground area is the preset's LAI; 100-600 fruit, some inside;
    row neighbours overlap the crown, the next row stands across the alley; no fruit enters any tree
    (trimesh containment of wood and leaf surface points of the main tree and every neighbour)."""
    p = write_job(tmp_path, name="hedge", scenes=1, views=1, width=96, height=72, scene="orchard",
                  extra='engine = "raster"')
    render_job(p, progress=False)
    assert main(["validate", str(tmp_path / "out-hedge")]) == 0
    capsys.readouterr()
    job = load_job(p)
    assets = load_assets(job.job["models"], job.job["occluders"], [1, 2])
    spec = load_spec(tmp_path / "out-hedge" / "train_pbr" / "000000" / layout.SCENE_SPEC)
    occ, fruits = spec["occluders"], spec["fruits"]
    g = occ[1]["generator"]
    sk = tree.skeleton(g["seed"], g["params"])
    lm = assets.occluder_shape(occ[1]).mesh
    tri = lm.vertices[lm.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert 4.0 <= area / (np.pi * sk.radii[0] * sk.radii[1]) <= 6.0  # preset lai = 5
    assert len(lm.faces) // tree.LEAF_FACES >= 10_000 and g["leaf_instances"] is True
    assert 100 <= len(fruits) <= 600
    q = (np.array([f["t"] for f in fruits]) - sk.centre) / sk.radii
    assert (np.einsum("ij,ij->i", q, q) < 0.8**2).sum() >= 1  # a share hangs inside the crown
    r_main = sk.radii[0]
    for o in occ:
        if o["kind"] == "neighbour_wood":
            r_nb = tree.skeleton(o["generator"]["seed"], o["generator"]["params"]).radii[0]
            x, y = o["t"][:2]
            if abs(y) < 1000:  # the same row: 2-3.5 m apart (+ jitter), crowns overlapping
                assert 2000 < abs(x) < 3700 and abs(x) < r_main + r_nb
            else:
                assert y >= r_main + r_nb + 1400
    peds = np.asarray(occ[0]["generator"]["peduncles"]).reshape(-1, 7)
    assert len(peds) == len(fruits)
    posed = [(o, (assets.occluder_shape(o).mesh.vertices @ np.asarray(o["R"]).T + o["t"]))
             for o in occ if o["kind"] != "ground"]
    rng = np.random.default_rng(0)
    checked = 0
    for gi in rng.choice(len(fruits), 40, replace=False):
        f = fruits[gi]
        shape = assets.models[f["obj_id"]]
        fm = trimesh.Trimesh(shape.mesh.vertices @ f["R"].T + f["t"], shape.mesh.faces, process=False)
        for o, v in posed:
            m = assets.occluder_shape(o).mesh
            near = np.flatnonzero(np.linalg.norm(v - f["t"], axis=1) < shape.radius + 60)
            if len(near) == 0:
                continue
            fc = np.unique(np.flatnonzero(np.isin(m.faces, near).any(1)))
            pts = _surface_points(m, fc) @ np.asarray(o["R"]).T + o["t"]
            if o["kind"] == "tree_wood":  # the fruit's own peduncle touches it by design
                a, b = peds[gi, :3], peds[gi, 3:6]
                s = np.clip((pts - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
                pts = pts[np.linalg.norm(pts - a - s[:, None] * (b - a), axis=1) > peds[gi, 6] + 1.0]
            assert not fm.contains(pts).any(), f"{o['kind']} enters fruit {gi}"
            checked += len(pts)
    assert checked > 10_000
