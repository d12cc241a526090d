"""The sampler's speed-ups give the answers of the plain computations they replace (issue 28 item 1):
scalar fast paths of hwangmod.core.exact (the same bits as the array path), the view checks' culls
(hwangmod.scene.views: the same visible-pixel counts and lens verdicts as rasterising / measuring every
triangle and vertex), the KD-tree candidates of the leaf and wood tests (hwangmod.scene.layouts.orchard_fruit:
the same leaves dropped, the same wood verdicts as scanning every leaf / segment / probe)."""

import numpy as np
import pytest

from conftest import write_job
from hwangmod.core import exact
from hwangmod.core.geometry import camera_centre, look_at, random_rotation, transform
from hwangmod.core.raster import rasterize
from hwangmod.farm.job import load_job
from hwangmod.scene import assets as assets_mod
from hwangmod.scene import tree, views
from hwangmod.scene.assets import any_inside_hull, inside_hull, load_assets
from hwangmod.scene.layouts import orchard_fruit as of
from hwangmod.scene.sampler import sample_scene
from hwangmod.scene.spec import posed_meshes


def _bits(x):
    return np.asarray(x, np.float64).tobytes()


def test_exact_scalar_paths_are_the_array_bits():
    rng = np.random.default_rng(3)
    xs = np.concatenate([rng.uniform(-7, 7, 6000), rng.uniform(-1e5, 1e5, 6000), rng.normal(0, 1e-4, 2000),
                         np.arange(-300, 300) * (np.pi / 4), [0.0, -0.0, 1e-300, -5e-324, 0.5, -2.5]])
    s, c = exact.sin(xs), exact.cos(xs)  # the array path
    s2, c2 = exact.sincos_many(xs)
    assert _bits(s) == _bits(s2) and _bits(c) == _bits(c2)
    assert _bits([exact.sin(float(x)) for x in xs]) == _bits(s)
    assert _bits([exact.cos(float(x)) for x in xs]) == _bits(c)
    assert np.abs(s - np.sin(xs)).max() < 1e-11 and np.abs(c - np.cos(xs)).max() < 1e-11  # and they are sin / cos
    assert isinstance(exact.sin(0.3), float) and isinstance(exact.cos(np.float64(0.3)), float)
    v = rng.normal(0, 300, (4000, 3))
    w = rng.normal(0, 300, (4000, 3))
    rows_dot, rows_norm = exact.dot(v, w, axis=1), exact.norm(v, axis=1)  # the (N, 3) path
    assert _bits([exact.dot(a, b) for a, b in zip(v, w)]) == _bits(rows_dot)
    assert _bits([exact.norm(a) for a in v]) == _bits(rows_norm)
    assert _bits([exact.norm(a, axis=-1, keepdims=True)[0] for a in v]) == _bits(rows_norm)
    assert exact.norm(v[0], axis=-1, keepdims=True).shape == (1,)
    long = rng.normal(size=(50, 7))
    assert _bits([exact.dot(a, a) for a in long]) == _bits(exact.dot(long, long, axis=1))


def test_spread_facets_cache_gives_the_uncached_answer():
    rng = np.random.default_rng(1)
    n = rng.normal(size=(300, 3))
    eq = np.c_[n / np.linalg.norm(n, axis=1, keepdims=True), -rng.uniform(20, 30, 300)]
    first = assets_mod._spread_facets(eq)
    assert np.array_equal(first, assets_mod._spread_facets_of(eq, assets_mod.CULL_DIRECTIONS))
    assert np.array_equal(assets_mod._spread_facets(eq.copy()), first)
    pts = rng.normal(0, 20, (500, 3))
    assert np.array_equal(inside_hull(eq, pts), (pts @ eq[:, :3].T + eq[:, 3]).max(1) <= 0)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """(job, assets, spec) of one scene of the orchard preset (a hedgerow: instanced leaves, 100+ fruit), 160x120."""
    d = tmp_path_factory.mktemp("culls")
    job = load_job(write_job(d, scene="orchard", width=160, height=120, views=1))
    j = job.job
    assets = load_assets(j["models"], j["occluders"], [1, 2], j["models_eval"])
    return job, assets, sample_scene(job.preset, job.sampling(), assets, 0)


def _brute_visible(view, fruits, occluders, assets, K, w, h):
    meshes, ids = posed_meshes(fruits, occluders, assets, view["R_w2c"], view["t_w2c"])
    _, idx = rasterize(K, w, h, meshes, ids)
    counts = np.bincount(idx.ravel(), minlength=len(fruits) + 1)[1 : len(fruits) + 1]
    return int(counts.max())


def _brute_lens(view, fruits, occluders, assets, min_mm=views.LENS_CLEARANCE_MM):
    eye = camera_centre(view)
    if any(np.linalg.norm(f["t"] - eye) < assets.models[f["obj_id"]].radius + min_mm for f in fruits):
        return False
    return all(np.linalg.norm(transform(o["R"], o["t"], assets.occluder_shape(o).mesh.vertices * o["scale"]) - eye,
                              axis=1).min() >= min_mm for o in occluders)


def test_view_culls_give_the_full_raster_counts(scene):
    """Views at 0.1-1.6 m from random fruit (some at the lens, in the leaves, looking past the tree): the
    culled rasterisation counts the same most-visible-fruit pixels as rasterising every triangle, and the
    lens check agrees with measuring every vertex."""
    job, assets, spec = scene
    K, w, h = views.small_camera(job.sampling())
    fruits, occ = spec["fruits"], spec["occluders"]
    rng = np.random.default_rng(11)
    cases = list(spec["views"])
    for _ in range(4):
        target = fruits[rng.integers(len(fruits))]["t"]
        d = rng.uniform(100, 1600)
        az = rng.uniform(-np.pi, 0)
        eye = target + d * np.array([np.cos(az), np.sin(az), rng.uniform(-0.3, 0.6)])
        R, t = look_at(eye, target + rng.normal(0, 200, 3))
        cases.append({"R_w2c": R, "t_w2c": t})
    seen = 0
    for v in cases:
        got = views.visible_fruit_px(v, fruits, occ, assets, K, w, h)
        assert got == _brute_visible(v, fruits, occ, assets, K, w, h)
        seen += got > 0
        assert views.clear_of_lens(v, fruits, occ, assets) == _brute_lens(v, fruits, occ, assets)
        assert views.clear_of_lens(v, fruits, occ, assets, 400.0) == _brute_lens(v, fruits, occ, assets, 400.0)
    assert seen >= 3


def _brute_leaf_hits(gen, fruits, assets, margin=of.LEAF_FRUIT_MARGIN_MM):
    lv = tree.leaves(gen["seed"], gen["params"], gen["lod"], bool(gen.get("leaf_instances", False)))
    probes = np.concatenate([lv.verts, lv.verts[:, tree.leaf_faces()].mean(2)], axis=1)
    reach = np.linalg.norm(lv.verts - lv.base[:, None], axis=2).max(1)
    drop = np.zeros(len(lv.verts), bool)
    for fu in fruits:  # every leaf's distance, every probe of the leaves in reach against every facet
        shape = of.coarse(assets.models[fu["obj_id"]])
        c = np.flatnonzero(np.linalg.norm(lv.base - fu["t"], axis=1) < shape.radius + reach + margin + 1e-6)
        local = ((probes[c] - fu["t"]) @ np.asarray(fu["R"])).reshape(-1, 3)
        inside = (local @ shape.hull_eq[:, :3].T + shape.hull_eq[:, 3]).max(1) <= margin
        drop[c] |= inside.reshape(len(c), -1).any(1)
    return np.flatnonzero(drop)


def test_leaf_candidates_drop_the_leaves_a_full_scan_drops(scene):
    _, assets, spec = scene
    gen = spec["occluders"][1]["generator"]
    fruits = spec["fruits"][:25]
    got = of.leaves_touching_fruit(gen, fruits, assets)
    assert len(got) > 0 and np.array_equal(got, _brute_leaf_hits(gen, fruits, assets))
    hits = of.leaf_hits(gen, fruits, assets)
    assert of.union_of_hits(hits[::2]) == of.leaves_touching_fruit(gen, fruits[::2], assets)


def _brute_hits_wood(shape, R, t, p0, p1, r, margin=of.WOOD_MARGIN_MM):
    near = of._seg_dist(t[None], p0, p1)[0] < shape.radius + r + margin  # every segment
    if not near.any():
        return False
    P = shape.probe_pts @ np.asarray(R).T + t  # every probe against every segment in reach
    if (of._seg_dist(P, p0[near], p1[near]) < r[near][None] + margin).any():
        return True
    local = (of.tube_probes(p0[near], p1[near], r[near]) - t) @ np.asarray(R)
    return any_inside_hull(shape.hull_eq, local, margin)


def test_wood_candidates_give_the_full_scan_verdicts(scene):
    """Fruit posed at random near twig tips, scaffolds and the trunk: the KD-tree pruned test agrees with
    measuring every probe against every wood segment, with and without segment candidates."""
    _, assets, spec = scene
    gen = spec["occluders"][0]["generator"]
    sk = tree.wood_segments(gen)
    wood_r = np.maximum(sk.r0, sk.r1)
    shape = of.coarse(assets.models[1])
    rng = np.random.default_rng(5)
    hits = 0
    for k in range(40):
        seg = rng.integers(len(sk.p0)) if k % 3 else rng.integers(12)  # trunk and scaffolds too
        t = sk.p0[seg] + rng.uniform(0, 1) * (sk.p1[seg] - sk.p0[seg]) + rng.normal(0, shape.radius, 3)
        R = random_rotation(rng)
        want = _brute_hits_wood(shape, R, t, sk.p0, sk.p1, wood_r)
        assert of.fruit_hits_wood(shape, R, t, sk.p0, sk.p1, wood_r) == want
        cand = np.flatnonzero(np.linalg.norm((sk.p0 + sk.p1) / 2 - t, axis=1)
                              < shape.radius + np.linalg.norm(sk.p1 - sk.p0, axis=1).max() / 2 + wood_r.max() + 2)
        assert of.fruit_hits_wood(shape, R, t, sk.p0, sk.p1, wood_r, cand=cand) == want
        hits += want
    assert 4 <= hits <= 36
