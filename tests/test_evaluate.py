"""Evaluator: GT as results scores perfectly; symmetric turns, translations and perturbations give the
errors and recalls that geometry and the thresholds imply; malformed result files are clear errors."""

import numpy as np
import pytest

from conftest import write_job
from hwangmod.bop import jsonio
from hwangmod.cli import main
from hwangmod.core.geometry import rot_about
from hwangmod.evaluate import pose_error as pe
from hwangmod.evaluate.data import load_split
from hwangmod.evaluate.poses import evaluate_poses
from hwangmod.evaluate.results import load_results, parse_result_filename, result_filename, save_results
from hwangmod.evaluate.ripeness import evaluate_ripeness
from hwangmod.farm.runner import render_job


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval")
    job = write_job(d, "ev", scenes=2, views=2, width=128, height=96, extra='engine = "raster"\n')
    job.write_text(job.read_text().replace("[job]\n", '[job]\nsplit = "test"\n'))
    render_job(job, progress=False)
    return d / "out-ev"


@pytest.fixture(scope="module")
def gt(ds):
    return load_split(ds, "test")


def gt_rows(gt, fn=None):
    rows = []
    for (sid, im), img in sorted(gt.images.items()):
        for g, inf in zip(img["gts"], img["infos"]):
            R, t = g["cam_R_m2c"], g["cam_t_m2c"]
            if fn is not None:
                R, t = fn(g, R, t)
            # score = visibility, as a detector would rank them: the targets' top-inst_count estimates
            # are then the most visible GTs (the valid ones)
            rows.append({"scene_id": sid, "im_id": im, "obj_id": g["obj_id"], "score": 0.5 + inf["visib_fract"] / 2,
                         "R": R, "t": t, "time": 0.05})
    return rows


def test_gt_as_results_scores_perfectly(gt, ds, tmp_path, capsys):
    rep = evaluate_poses(gt_rows(gt), gt)
    assert rep["valid_gts"] > 5
    assert rep["bop19"] == {"AR_MSSD": 1.0, "AR_MSPD": 1.0, "AR_VSD": 1.0, "AR": 1.0}
    for v in rep["accuracy"].values():
        assert v["ADD"] == v["ADD-S"] == v["ADD(-S)"] == v["5cm5deg"] == v["proj5px"] == 100.0
    inst = rep["instances"]
    assert all(r["matched"] and r["add"] < 1e-9 and r["adi"] < 1e-9 and r["te"] < 1e-9 and r["re"] < 1e-5 for r in inst)
    assert abs(rep["times"]["fps"] - 20.0) < 1e-9
    path = tmp_path / "gt_hwangmod-test.csv"
    save_results(path, gt_rows(gt))
    assert main(["eval", "poses", str(path), "--dataset", str(ds), "--split", "test", "--plots", str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out
    assert "AR 1.000" in out and "100.0%" in out
    assert (tmp_path / "p" / "pose_accuracy.png").exists() and (tmp_path / "p" / "pose_errors.png").exists()


def test_symmetric_half_turn_add_s_small_add_large(gt):
    turn = rot_about([0, 0, 1], np.pi)
    rep = evaluate_poses(gt_rows(gt, lambda g, R, t: (R @ turn, t)), gt, vsd=False)
    for r in rep["instances"]:
        assert r["adi"] < 0.02 * r["diameter"]
        assert r["add"] > 0.3 * r["diameter"]
    acc = rep["accuracy"]["mean"]
    assert acc["ADD-S"] == 100.0 and acc["ADD"] == 0.0 and acc["ADD(-S)"] == 100.0  # citrus are declared symmetric
    assert rep["bop19"]["AR_MSSD"] > 0.9  # MSSD accepts the turn (up to the model's imperfect symmetry)


def test_translation_offset(gt):
    d = 7.0
    rep = evaluate_poses(gt_rows(gt, lambda g, R, t: (R, t + np.array([d, 0, 0]))), gt, vsd=False)
    for r in rep["instances"]:
        assert abs(r["add"] - d) < 1e-9 and abs(r["te"] - d) < 1e-9
        assert 0 < r["adi"] <= d + 1e-9


def test_mssd_mspd_hand_computed():
    ring = np.array([[10 * np.cos(a), 10 * np.sin(a), z] for a in np.linspace(0, 2 * np.pi, 37)[:-1] for z in (-5.0, 5.0)])
    info = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
    syms = pe.symmetry_transforms(info)
    assert len(syms[0]) == 315 and np.allclose(syms[0][0], np.eye(3))
    I, t = np.eye(3), np.array([0.0, 0.0, 500.0])  # noqa: E741
    # a half turn about the axis: the toolkit's 315 steps miss pi by pi/315, leaving r * 2 sin(pi/630)
    half = rot_about([0, 0, 1], np.pi)
    assert pe.mssd(half, t, I, t, ring, syms) == pytest.approx(10 * 2 * np.sin(np.pi / 630), rel=1e-6)
    assert pe.mssd(I, t, I, t, ring, syms) == pytest.approx(0.0, abs=1e-9)
    # a shift along the axis: every symmetry leaves at least the shift, identity exactly it
    assert pe.mssd(I, t + [0, 0, 3.0], I, t, ring, syms) == pytest.approx(3.0)
    # MSPD without symmetry: a lateral shift dx at depth z moves a point by f dx / z px, most for the nearest
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    none = pe.symmetry_transforms({})
    assert pe.mspd(I, t + [2.0, 0, 0], I, t, K, ring, none) == pytest.approx(600 * 2.0 / 495.0)
    # batch versions agree with the single ones
    Rs = np.stack([half, I, rot_about([1, 0, 0], 0.3)])
    ts = np.stack([t, t + [1, 2, 3], t])
    gR, gt_ = np.stack([I] * 3), np.stack([t] * 3)
    assert np.allclose(pe.mssd_batch(Rs, ts, gR, gt_, ring, syms), [pe.mssd(a, b, I, t, ring, syms) for a, b in zip(Rs, ts)])
    assert np.allclose(pe.adi_batch(Rs, ts, gR, gt_, ring), [pe.adi(a, b, I, t, ring) for a, b in zip(Rs, ts)])
    assert np.allclose(pe.add_batch(Rs, ts, gR, gt_, ring), [pe.add(a, b, I, t, ring) for a, b in zip(Rs, ts)])


def test_recall_follows_the_thresholds(gt):
    """A shift of 0.12 diameters along each fruit's symmetry axis: MSSD/diameter = 0.12 exactly, so the
    MSSD recall is 0 at thresholds 0.05 and 0.10 and 1 from 0.15 on: AR_MSSD = 0.8."""
    def shift(g, R, t):
        return R, t + R @ np.array([0, 0, 0.12 * gt.models[g["obj_id"]].diameter])

    rep = evaluate_poses(gt_rows(gt, shift), gt, vsd=False)
    rec = rep["recall_mssd"]
    assert rec[0.05] == rec[0.1] == 0.0 and all(rec[k] == 1.0 for k in rec if k > 0.11)
    assert rep["bop19"]["AR_MSSD"] == pytest.approx(0.8)
    assert rep["accuracy"]["mean"]["ADD"] == 0.0  # 0.12 d > 0.1 d


def test_missing_estimates_lower_recall(gt):
    rows = gt_rows(gt)
    keep = rows[::2]
    rep = evaluate_poses(keep, gt, vsd=False)
    assert 0 < rep["bop19"]["AR_MSSD"] < 1 and rep["accuracy"]["mean"]["ADD"] < 100


def test_ripeness_confusion(gt, ds, tmp_path, capsys):
    rows = gt_rows(gt)
    perfect = evaluate_ripeness(rows, gt)
    assert perfect["accuracy"] == 1.0 and perfect["detection_recall"] == 1.0 and perfect["spurious"] == 0
    n_fruit = perfect["matched"]
    flipped = [dict(r, obj_id=3 - r["obj_id"]) if i % 5 == 0 else r for i, r in enumerate(rows)]
    far = dict(rows[0], t=np.array([5000.0, 5000.0, 600.0]))  # off-image: spurious
    rep = evaluate_ripeness(flipped[1:] + [far], gt)
    m = np.array(rep["confusion"]["matrix"])
    assert m[2, :2].sum() == 1  # the spurious detection
    # independent count: which GT fruit (visib >= 0.1) got a flipped label, which lost its detection
    visible = []
    for (_sid, _im), img in sorted(gt.images.items()):
        for _g, inf in zip(img["gts"], img["infos"]):
            visible.append(inf["visib_fract"] >= 0.1)
    flipped_vis = sum(1 for i, v in enumerate(visible) if v and i % 5 == 0 and i > 0)
    missed = 1 if visible[0] else 0
    assert m[:2, 2].sum() == missed
    assert m[0, 1] + m[1, 0] == flipped_vis
    assert rep["matched"] == n_fruit - missed
    # a detection behind the camera has no box: spurious, and it takes no GT fruit
    behind = dict(rows[0], t=-np.asarray(rows[0]["t"], float))
    rep = evaluate_ripeness(rows + [behind], gt)
    assert rep["spurious"] == 1 and rep["matched"] == n_fruit and rep["accuracy"] == 1.0
    path = tmp_path / "r_hwangmod-test.csv"
    save_results(path, rows)
    assert main(["eval", "ripeness", str(path), "--dataset", str(ds), "--split", "test"]) == 0
    assert "ripeness accuracy 100.00%" in capsys.readouterr().out


def test_results_round_trip_and_names(tmp_path, gt):
    rows = gt_rows(gt)[:3]
    p = tmp_path / "m_hwangmod-test.csv"
    save_results(p, rows)
    back = load_results(p)
    assert len(back) == 3 and all(np.array_equal(a["R"], b["R"]) and np.array_equal(a["t"], b["t"]) for a, b in zip(rows, back))
    assert parse_result_filename("effpose_hwangmod-test-pbr_v2.csv") == {
        "method": "effpose", "dataset": "hwangmod", "split": "test", "split_type": "pbr", "id": "v2"}
    assert result_filename("effpose", "hwangmod", "test") == "effpose_hwangmod-test.csv"


@pytest.mark.parametrize("content,msg", [
    ("scene_id,im_id,obj_id,score,R,t,time\n0,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 500\n", "line 2: expected 7"),
    ("0,0,1,0.9,1 0 0 0 1 0 0 0,0 0 500,-1\n", "line 1: R needs 9 values"),
    ("0,0,1,high,1 0 0 0 1 0 0 0 1,0 0 500,-1\n", "line 1:"),
    ("0,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n0,0,2,0.8,1 0 0 0 1 0 0 0 1,0 0 500,0.2\n", "line 2: time"),
    ("0,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 nan,-1\n", "NaN"),
    ("", "no results"),
    ("0,0,1,0.9,1 0 0 0 1 0 0 0 1,0 0 500,-1\n\n", "line 2"),
])
def test_malformed_csv_one_line_exit_2(ds, tmp_path, capsys, content, msg):
    p = tmp_path / "bad_hwangmod-test.csv"
    p.write_text(content)
    rc = main(["eval", "poses", str(p), "--dataset", str(ds), "--split", "test"])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and str(p) in err and len(err.strip().splitlines()) == 1, err


def test_bad_dataset_for_eval(ds, tmp_path, capsys):
    p = tmp_path / "x_hwangmod-test.csv"
    save_results(p, [{"scene_id": 0, "im_id": 0, "obj_id": 1, "score": 1.0, "R": np.eye(3), "t": np.ones(3)}])
    assert main(["eval", "poses", str(p), "--dataset", str(ds), "--split", "nope"]) == 2
    assert "split 'nope' not found" in capsys.readouterr().err
    assert jsonio.load_targets(ds / "test_targets_bop19.json")


def test_bounded_symmetry_search_equals_brute_force(gt):
    """mssd/mspd skip symmetries by an exact lower bound: they must equal the toolkit's full min-max."""
    m = gt.models[1]
    syms = pe.symmetry_transforms(m.info)
    K = gt.images[(0, 0)]["K"]
    rng = np.random.default_rng(0)
    for _ in range(10):
        Re, Rg = rot_about(rng.normal(size=3), rng.uniform(0, 3)), rot_about(rng.normal(size=3), rng.uniform(0, 3))
        tg = np.array([0, 0, 500.0])
        te_ = tg + rng.normal(size=3) * 20
        qe = m.pts @ Re.T + te_
        full = [m.pts @ (Rg @ R).T + (Rg @ t + tg) for R, t in zip(*syms)]
        assert pe.mssd(Re, te_, Rg, tg, m.pts, syms) == pytest.approx(min(np.linalg.norm(qe - q, axis=1).max() for q in full))

        def px(P):
            uv = P @ K.T
            return uv[:, :2] / uv[:, 2:3]

        want = min(np.linalg.norm(px(qe) - px(q), axis=1).max() for q in full)
        assert pe.mspd(Re, te_, Rg, tg, K, m.pts, syms) == pytest.approx(want)


def _with_duplicate(gt, key, gid, shift_mm, visib=0.05):
    """A copy of the split where image ``key`` gains a low-visibility GT of the same object as GT
    ``gid``, ``shift_mm`` away (x, camera frame): not a valid target (visib < 0.1, not in inst_count)."""
    import copy

    g2 = copy.deepcopy(gt)
    img = g2.images[key]
    g = dict(img["gts"][gid], cam_t_m2c=np.asarray(img["gts"][gid]["cam_t_m2c"], float) + [shift_mm, 0, 0])
    img["gts"].append(g)
    img["infos"].append(dict(img["infos"][gid], visib_fract=visib, px_count_visib=0))
    return g2


def test_invalid_gt_never_takes_an_estimate(gt):
    """The toolkit's match_poses matches estimates to valid GTs only. A duplicate GT of 5 % visibility
    3 mm beside a fruit, and that fruit's estimate 2 mm off towards it (1 mm from the duplicate): the
    estimate must still be credited to the valid fruit, so AR equals the AR of the split without the
    duplicate (hwangmod used to give the estimate to the duplicate and lose the fruit at every threshold)."""
    key = next(k for k, img in sorted(gt.images.items()) if any(t["scene_id"] == k[0] and t["im_id"] == k[1]
                                                                  for t in gt.targets))
    img = gt.images[key]
    tgt_objs = {t["obj_id"]: t["inst_count"] for t in gt.targets if (t["scene_id"], t["im_id"]) == key}
    gid = max((k for k, g in enumerate(img["gts"]) if g["obj_id"] in tgt_objs),
              key=lambda k: img["infos"][k]["visib_fract"])
    dup = _with_duplicate(gt, key, gid, 3.0)

    def nudge(g, R, t):
        same = g["obj_id"] == img["gts"][gid]["obj_id"] and np.array_equal(g["cam_t_m2c"], img["gts"][gid]["cam_t_m2c"])
        return R, t + np.array([2.0, 0, 0]) * same

    rows = gt_rows(gt, nudge)
    base = evaluate_poses(rows, gt)
    with_dup = evaluate_poses(rows, dup)
    assert with_dup["valid_gts"] == base["valid_gts"]
    assert with_dup["bop19"] == base["bop19"]
    assert base["bop19"]["AR_MSSD"] == 1.0  # 2 mm < 5 % of a 60+ mm diameter
    # the duplicate is strictly closer to the estimate: a matcher that let it compete would lose the fruit
    g, gd = img["gts"][gid], dup.images[key]["gts"][-1]
    m = dup.models[g["obj_id"]]
    est_t = np.asarray(g["cam_t_m2c"], float) + [2.0, 0, 0]
    syms = pe.symmetry_transforms(m.info)
    e_dup = pe.mssd(g["cam_R_m2c"], est_t, gd["cam_R_m2c"], gd["cam_t_m2c"], m.pts, syms)
    e_fruit = pe.mssd(g["cam_R_m2c"], est_t, g["cam_R_m2c"], g["cam_t_m2c"], m.pts, syms)
    assert e_dup < e_fruit < 0.05 * m.diameter


def test_vsd_skip_uses_projected_spheres(gt):
    """eval_calc_errors skips VSD (= 1) only when the *projected* bounding spheres are disjoint; an
    estimate a little more than one diameter away in 3D (MSSD's skip) but overlapping in the image is
    rendered and scored."""
    from hwangmod.evaluate.poses import VSD_TAUS, vsd_pair

    key, img = next((k, v) for k, v in sorted(gt.images.items()) if v["gts"])
    gid = max(range(len(img["gts"])), key=lambda k: img["infos"][k]["visib_fract"])
    g = img["gts"][gid]
    m = gt.models[g["obj_id"]]
    depth = gt.depth(*key)
    tg = np.asarray(g["cam_t_m2c"], float)
    behind = {"R": g["cam_R_m2c"], "t": tg + m.diameter * np.array([0.75, 0, 0.75])}
    assert np.linalg.norm(behind["t"] - tg) > m.diameter  # the 3D rule would skip it
    assert pe.overlapping_sphere_projections(m.diameter / 2, behind["t"], tg)
    e = vsd_pair(behind, g, depth, img["K"], m)
    # scored, not skipped: a 0.75 d step back leaves some rim pixels within tau = 0.5 d, none within
    # 0.05 d; an error never grows with tau; the GT itself scores 0 at every tau
    assert len(e) == len(VSD_TAUS) and all(0 <= a <= 1 for a in e) and e[-1] < 1.0 and e[0] > 0.9
    assert all(a >= b for a, b in zip(e, e[1:]))
    assert vsd_pair({"R": g["cam_R_m2c"], "t": tg}, g, depth, img["K"], m) == pytest.approx([0.0] * len(VSD_TAUS), abs=0.02)
    aside = {"R": g["cam_R_m2c"], "t": tg + m.diameter * np.array([1.2, 0, 0])}
    assert not pe.overlapping_sphere_projections(m.diameter / 2, aside["t"], tg)
    assert vsd_pair(aside, g, depth, img["K"], m) == [1.0] * len(VSD_TAUS)


@pytest.mark.parametrize("x,z,overlap", [(0.0, 900.0, True), (55.0, 500.0, True), (66.0, 500.0, False),
                                          (70.0, 700.0, True), (90.0, 800.0, False), (-60.0, 400.0, False)])
def test_overlapping_sphere_projections_against_rasterised_discs(x, z, overlap):
    """The toolkit's approximation against geometry: the rasterised silhouettes of two 30 mm spheres (at
    (0, 0, 500) and (x, 0, z) mm) share pixels exactly when the function says so (cases >= 2 px from the edge)."""
    import trimesh

    from hwangmod.core.raster import silhouette

    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    s = trimesh.creation.icosphere(subdivisions=4, radius=30.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    a = silhouette(K, 640, 480, v + [0, 0, 500.0], f)
    b = silhouette(K, 640, 480, v + [x, 0, z], f)
    assert bool((a & b).any()) == overlap
    assert pe.overlapping_sphere_projections(30.0, [0, 0, 500.0], [x, 0, z]) == overlap


def test_time_is_minus_one_when_any_row_is_unknown(gt):
    """eval_bop19_pose.py: average time per image, or -1 as soon as one row's time is negative."""
    from hwangmod.evaluate.poses import format_report

    rows = gt_rows(gt)
    images = {(r["scene_id"], r["im_id"]) for r in rows}
    for r in rows:
        r["time"] = 0.02 + 0.01 * r["im_id"]
    rep = evaluate_poses(rows, gt, vsd=False)
    want = np.mean([0.02 + 0.01 * im for _, im in images])
    assert rep["times"]["mean_s"] == pytest.approx(want) and rep["times"]["images"] == len(images)
    last = max(images)
    for r in rows:
        if (r["scene_id"], r["im_id"]) == last:
            r["time"] = -1.0
    rep = evaluate_poses(rows, gt, vsd=False)
    assert rep["times"]["mean_s"] == -1.0 and rep["times"]["fps"] is None and not rep["times"]["available"]
    assert "time: -1" in format_report(rep)


# ---------------------------------------------------------------- stem axis and translation error


def test_known_stem_tilt_and_offset_give_known_errors(gt, capsys):
    """A tilt of 20 deg about the model x axis tilts the stem (model +Z) by exactly 20 deg; a spin about
    the stem costs nothing; an offset of 5 mm is a 5 mm t error (hand-computed)."""
    from hwangmod.evaluate.poses import format_report

    tilt = rot_about([1, 0, 0], np.radians(20.0))
    rep = evaluate_poses(gt_rows(gt, lambda g, R, t: (R @ tilt, t + np.array([3.0, 4.0, 0.0]))), gt, vsd=False)
    s, te = rep["stem_axis_err_deg"], rep["t_err_mm"]
    n = rep["valid_gts"]
    assert s["instances"] == te["instances"] == n and s["matched"] == n
    assert s["median"] == pytest.approx(20.0) and s["p90"] == pytest.approx(20.0) and s["within_15"] == 0.0
    assert te["median"] == pytest.approx(5.0) and te["within_10pct_diameter"] == 100.0  # 5 mm < 5.7-6.4 mm
    assert all(r["stem_deg"] == pytest.approx(20.0) for r in rep["instances"])
    spin = rot_about([0, 0, 1], np.radians(120.0))
    rep = evaluate_poses(gt_rows(gt, lambda g, R, t: (R @ spin, t + np.array([0.0, 0.0, 12.0]))), gt, vsd=False)
    assert rep["stem_axis_err_deg"]["median"] == pytest.approx(0.0, abs=1e-5)
    assert rep["stem_axis_err_deg"]["within_15"] == 100.0
    assert rep["t_err_mm"]["median"] == pytest.approx(12.0) and rep["t_err_mm"]["within_10pct_diameter"] == 0.0
    text = format_report(rep)
    assert "stem_axis_err_deg: median 0.0 deg" in text and "t_err_mm: median 12.0 mm" in text


def test_stem_summary_counts_unmatched_as_outside():
    from hwangmod.evaluate.poses import stem_and_translation

    inst = [{"matched": True, "stem_deg": a, "te": e, "diameter": 60.0} for a, e in ((5.0, 1.0), (10.0, 2.0), (30.0, 9.0))]
    inst += [{"matched": False, "stem_deg": np.inf, "te": np.inf, "diameter": 60.0}]
    r = stem_and_translation(inst)
    s, t = r["stem_axis_err_deg"], r["t_err_mm"]
    assert s["median"] == 10.0 and s["p90"] == pytest.approx(26.0) and s["within_15"] == 50.0  # 2 of 4
    assert t["median"] == 2.0 and t["within_10pct_diameter"] == 50.0 and s["matched"] == 3 and s["instances"] == 4
    assert "3 matched" in s["population"] and "all 4 valid GT" in s["population"]
    empty = stem_and_translation([])
    assert empty["stem_axis_err_deg"]["median"] is None and empty["stem_axis_err_deg"]["within_15"] is None


def test_eval_plots_have_titles(gt, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from hwangmod.evaluate.poses import write_plots

    rep = evaluate_poses(gt_rows(gt), gt, vsd=False)
    titles = []
    orig = plt.Figure.savefig

    def spy(fig, *a, **k):
        titles.append([ax.get_title() for ax in fig.axes if ax.get_title()] + ([fig._suptitle.get_text()] if fig._suptitle else []))
        return orig(fig, *a, **k)

    plt.Figure.savefig = spy
    try:
        paths = write_plots(rep, tmp_path)
    finally:
        plt.Figure.savefig = orig
    assert len(paths) == 2 and all(p.exists() for p in paths)
    assert any("ADD / ADD-S" in t for t in titles[0]) and any("BOP19 recall" in t for t in titles[0])
    assert any("stem axis error" in t for t in titles[1]) and any("pose errors" in t for t in titles[1])


def test_mspd_box_bound_never_exceeds_mspd():
    """The image-box gap that lets the evaluator skip MSPD pairs is a lower bound of MSPD, checked on random
    poses of an asymmetric point set and of a ring with a continuous symmetry (near and far pairs)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    blob = rng.normal(size=(300, 3)) * [30, 20, 10]
    a = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.c_[30 * np.cos(a), 30 * np.sin(a), np.zeros_like(a)]
    ring_syms = pe.symmetry_transforms({"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]})
    identity = (np.eye(3)[None], np.zeros((1, 3)))
    skipped = 0
    for pts, syms in ((blob, identity), (ring, ring_syms)):
        sp = pe.sym_points(pts, syms)
        be_c = pe.corners([pts.min(axis=0), pts.max(axis=0)])
        bg_c = pe.corners([sp.reshape(-1, 3).min(axis=0), sp.reshape(-1, 3).max(axis=0)])
        for _ in range(150):
            Re, Rg = Rotation.random(2, random_state=rng.integers(1 << 30)).as_matrix()
            te = np.array([*rng.uniform(-300, 300, 2), rng.uniform(300, 1500)])
            tg = te + rng.normal(size=3) * rng.choice([5.0, 60.0, 300.0])
            tg[2] = max(tg[2], 200.0)
            be, bg = pe.projected_hull_box(K, Re, te, be_c), pe.projected_hull_box(K, Rg, tg, bg_c)
            lb, e = pe.box_gap(be, bg), pe.mspd(Re, te, Rg, tg, K, pts, syms, sp)
            assert lb <= e + 1e-9
            skipped += lb >= 50
    assert skipped > 20  # the bound does skip pairs
    assert pe.projected_hull_box(K, np.eye(3), [0, 0, 5.0], pe.corners([[-10, -10, -10], [10, 10, 10]])) is None


def test_mspd_skip_changes_no_match(gt, monkeypatch):
    """The same report with and without the MSPD skip: estimates shifted 3-40 px sideways (some pairs match
    at some thresholds, distant pairs are skipped)."""
    from hwangmod.evaluate import poses

    rng = np.random.default_rng(2)

    def shift(g, R, t):
        return R, np.asarray(t, float) + [rng.uniform(-1, 1) * 0.04 * t[2], 0, 0]

    rows = gt_rows(gt, shift)
    fast = evaluate_poses(rows, gt, vsd=False)
    monkeypatch.setattr(poses.pe, "box_gap", lambda a, b: 0.0)  # no pair is skipped
    full = evaluate_poses(rows, gt, vsd=False)
    assert fast["recall_mspd"] == full["recall_mspd"] and fast["bop19"] == full["bop19"]
    assert 0 < fast["bop19"]["AR_MSPD"] < 1
