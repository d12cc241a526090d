"""Tracker: Kalman algebra by hand, scripted identities (equality with the published SORT on every path:
tests/test_sort_paths.py), harvest order and modes (with and without hysteresis), MOT metrics against py-motmetrics, and the
end-to-end path on a rendered sequence (scene_tracks.json -> track -> eval tracking -> frames)."""

import json
from collections import Counter

import numpy as np
import pytest

from conftest import write_job
from hwangmod.cli import main
from hwangmod.evaluate.mot import clear_mot, hypotheses_from_mot, read_mot, sequence_frames, write_mot
from hwangmod.farm.runner import render_job
from hwangmod.track.harvest import GREEN, HARVEST, NAVIGATION, NO_FRUIT, HarvestPlanner, plan_frame
from hwangmod.track.run import mode_counts
from hwangmod.track.sort import Sort, bbox_to_z
from hwangmod.validate import validate_dataset


def _full_filter():
    F = np.eye(7)
    F[0, 4] = F[1, 5] = F[2, 6] = 1
    H = np.eye(4, 7)
    Q = np.diag([1, 1, 1, 1, 0.01, 0.01, 0.0001])
    R = np.diag([1, 1, 10, 10.0])
    P0 = np.diag([10, 10, 10, 10, 1e4, 1e4, 1e4])
    return F, H, Q, R, P0


def test_kalman_predict_update_by_hand():
    F, H, Q, R, P0 = _full_filter()
    b0, b1 = np.array([[10.0, 20.0, 50.0, 80.0]]), np.array([[14.0, 22.0, 55.0, 83.0]])
    s = Sort(min_hits=1)
    s.update(b0)
    x = np.r_[bbox_to_z(b0)[0], 0, 0, 0]
    assert np.allclose(s.x[0], x) and np.allclose(s.P[0], P0)
    s.update(b1)
    # by hand: x = F x, P = F P Fᵀ + Q, then the Kalman update (Joseph form)
    x, P = F @ x, F @ P0 @ F.T + Q
    assert P[0, 0] == pytest.approx(10 + 1e4 + 1) and P[0, 4] == pytest.approx(1e4)
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    x = x + K @ (bbox_to_z(b1)[0] - H @ x)
    IKH = np.eye(7) - K @ H
    P = IKH @ P @ IKH.T + K @ R @ K.T
    assert np.allclose(s.x[0], x, rtol=1e-12, atol=1e-9)
    assert np.allclose(s.P[0], P, rtol=1e-10, atol=1e-9)
    assert K[0, 0] == pytest.approx(10011 / 10012)


def _boxes(c, wh=(30.0, 30.0)):
    c = np.atleast_2d(c)
    return np.hstack([c - np.asarray(wh) / 2, c + np.asarray(wh) / 2])


def test_crossing_fruit_keep_their_ids():
    s = Sort(max_age=1, min_hits=1)
    ids = []
    for f in range(30):
        a, b = [20 + 6 * f, 100.0], [200 - 6 * f, 112.0]
        tr = s.update(np.vstack([_boxes(a), _boxes(b)]))
        left = tr.ids[np.argmin(tr.boxes[:, 0])]
        ids.append((left, set(tr.ids.tolist())))
    assert all(i == {1, 2} for _, i in ids)
    assert ids[0][0] == 1 and ids[-1][0] == 2  # they crossed and kept identities


def test_occluded_for_fewer_than_max_age_frames_keeps_id_and_new_fruit_gets_new_id():
    s = Sort(max_age=3, min_hits=1)
    seen = []
    for f in range(20):
        dets = [_boxes([50 + 3 * f, 60.0])]
        if not 8 <= f < 11:  # hidden for 3 frames (< max_age + 1 predictions)
            dets.append(_boxes([300 - 2 * f, 200.0]))
        if f >= 15:
            dets.append(_boxes([500.0, 50.0]))
        tr = s.update(np.vstack(dets))
        seen.append(dict(zip(np.round(tr.boxes[:, 1]).astype(int).tolist(), tr.ids.tolist())))
    assert {seen[f].get(185) for f in (0, 7, 11, 19)} == {2}  # box top y = 200 - 15
    assert seen[19][35] == 3 and seen[14].get(35) is None


def test_tracks_keep_class_and_smoothed_translation():
    s = Sort(min_hits=1, t_alpha=0.5, t_beta=0.1)
    s.update(_boxes([50, 50]), classes=[1], t=[[0, 0, 400.0]])
    tr = s.update(_boxes([52, 50]), classes=[1], t=[[0, 0, 380.0]])
    assert tr.classes.tolist() == [1] and tr.t[0, 2] == pytest.approx(390.0)  # 400 + 0.5 (380 - 400)
    # approaching at 20 mm per frame: the alpha-beta filter catches up (an average would lag 20 mm)
    for k in range(2, 60):
        tr = s.update(_boxes([52 + k, 50]), classes=[1], t=[[0, 0, 400.0 - 20 * k]])
    assert abs(tr.t[0, 2] - (400.0 - 20 * 59)) < 0.5
    # noise is smoothed: a stationary fruit measured with 5 mm noise
    rng = np.random.default_rng(0)
    s = Sort(min_hits=1)
    errs = []
    for _k in range(200):
        tr = s.update(_boxes([50, 50]), t=[[0, 0, 500 + rng.normal(0, 5)]])
        errs.append(tr.t[0, 2] - 500)
    assert np.std(errs[50:]) < 4.0


def test_harvest_modes_and_order():
    assert plan_frame([], np.zeros((0, 3))).mode == NO_FRUIT
    assert plan_frame([2, 2], [[0, 0, 200], [0, 0, 250]]).mode == GREEN
    p = plan_frame([1, 2, 1, 1], [[0, 0, 290], [0, 0, 100], [30, 40, 120], [0, 0, 600]])
    assert p.mode == HARVEST and p.order == [2, 0, 3] and p.nearest_ripe_mm == pytest.approx(np.sqrt(30**2 + 40**2 + 120**2))
    assert plan_frame([1], [[0, 0, 300.0]]).mode == HARVEST  # at the threshold
    assert plan_frame([1], [[0, 0, 300.001]]).mode == NAVIGATION
    assert plan_frame([1], [[0, 0, 350.0]], tool_point_mm=(0, 0, 100)).mode == HARVEST


def test_hysteresis_stops_flicker():
    zs = [320, 305, 298, 303, 306, 299, 309, 312, 295]
    plain = [HarvestPlanner(300).step([1], [[0, 0, z]]).mode for z in zs]  # a fresh planner per frame
    p = HarvestPlanner(300, hysteresis_mm=10)
    hyst = [p.step([1], [[0, 0, z]]).mode for z in zs]
    assert plain == [NAVIGATION, NAVIGATION, HARVEST, NAVIGATION, NAVIGATION, HARVEST, NAVIGATION, NAVIGATION, HARVEST]
    assert hyst == [NAVIGATION, NAVIGATION, HARVEST, HARVEST, HARVEST, HARVEST, HARVEST, NAVIGATION, HARVEST]
    with pytest.raises(ValueError):
        HarvestPlanner(300, hysteresis_mm=-1)


def test_mot_metrics_match_motmetrics():
    mm = pytest.importorskip("motmetrics")
    rng = np.random.default_rng(3)
    for trial in range(4):
        n, frames = 6, 40
        c = rng.uniform(50, 400, (n, 2))
        v = rng.normal(0, 4, (n, 2))
        seq = {}
        acc = mm.MOTAccumulator(auto_id=False)
        swap_at = rng.integers(5, 35)
        for f in range(frames):
            c += v
            vis = rng.random(n) > 0.15
            gids = [i + 1 for i in range(n) if vis[i]]
            gb = _boxes(c[vis]) if vis.any() else np.zeros((0, 4))
            hv = vis & (rng.random(n) > 0.1)
            hids = [(i + 101 if f < swap_at or i > 1 else 102 - i) for i in range(n) if hv[i]]  # ids 1,2 swap
            hb = _boxes(c[hv] + rng.normal(0, 4, (hv.sum(), 2))) if hv.any() else np.zeros((0, 4))
            if rng.random() < 0.3:  # a false positive
                hids.append(900 + f)
                hb = np.vstack([hb, _boxes([[600.0, 600.0]])])
            seq[f] = (gids, gb, hids, hb)
            d = mm.distances.iou_matrix(_xywh(gb), _xywh(hb), max_iou=0.5)
            acc.update(gids, hids, d, frameid=f)
        ours = clear_mot(seq)
        ref = mm.metrics.create().compute(acc, metrics=["num_objects", "num_misses", "num_false_positives",
                                                        "num_switches", "num_fragmentations", "mota", "motp", "idf1"],
                                          name="x").iloc[0]
        for k in ("num_objects", "num_misses", "num_false_positives", "num_switches", "num_fragmentations"):
            assert ours[k] == ref[k], (trial, k, ours[k], ref[k])
        for k in ("mota", "motp", "idf1"):
            assert ours[k] == pytest.approx(ref[k], abs=1e-9), (trial, k)


def test_mot_file_to_frame_hypotheses(tmp_path):
    rows = [(1, 7, 10.0, 20.0, 30.0, 40.0, 0.9), (1, 8, 100.5, 50.25, 10.0, 12.0, 1.0), (3, 7, 12.0, 22.0, 30.0, 40.0, 0.8)]
    p = tmp_path / "000000.txt"
    write_mot(p, rows)
    assert p.read_text().splitlines()[1] == "1,8,100.50,50.25,10.00,12.00,1.0000,-1,-1,-1"
    back = read_mot(p)
    assert back == rows
    hyp = hypotheses_from_mot(back)
    assert sorted(hyp) == [0, 2]  # frame = im_id + 1
    assert hyp[0][0] == [7, 8] and hyp[2][0] == [7]
    assert np.array_equal(hyp[0][1], [[10, 20, 40, 60], [100.5, 50.25, 110.5, 62.25]])
    assert np.array_equal(hyp[2][1], [[12, 22, 42, 62]])
    # against a ground truth: frame 1 has no hypothesis (a miss), frame 2 the same boxes
    truth = {0: [(1, [10, 20, 40, 60]), (2, [100.5, 50.25, 110.5, 62.25])], 1: [(1, [11, 21, 41, 61])],
             2: [(1, [12, 22, 42, 62])]}
    seq = sequence_frames(truth, hyp)
    assert seq[1][2] == [] and seq[1][3].shape == (0, 4) and seq[0][0] == [1, 2]
    r = clear_mot(seq)
    assert (r["num_objects"], r["num_matches"], r["num_misses"], r["num_false_positives"], r["num_switches"]) == (4, 3, 1, 0, 0)
    assert r["num_fragmentations"] == 1 and r["mota"] == pytest.approx(0.75) and r["motp"] == pytest.approx(0.0)


def test_mode_counts():
    res = {0: {"modes": [{"mode": HARVEST}, {"mode": NAVIGATION}, {"mode": HARVEST}]},
           3: {"modes": [{"mode": NO_FRUIT}]}, 4: {"modes": []}}
    assert mode_counts(res) == {HARVEST: 2, NAVIGATION: 1, NO_FRUIT: 1}
    assert mode_counts({}) == {}


def _xywh(b):
    b = np.asarray(b, float).reshape(-1, 4)
    return np.column_stack([b[:, :2], b[:, 2:] - b[:, :2]])


@pytest.fixture(scope="module")
def sequence_ds(tmp_path_factory):
    d = tmp_path_factory.mktemp("seq")
    job = write_job(d, "seq", scenes=2, views=8, width=128, height=96,
                    extra='engine = "raster"\n[sequence]\nenabled = true\ntrajectory = "approach"\nstart_mm = 800.0\nend_mm = 200.0\n')
    render_job(job, progress=False)
    return d / "out-seq"


def test_sequence_scenes_have_tracks_and_validate(sequence_ds):
    st = json.loads((sequence_ds / "train_pbr" / "000000" / "scene_tracks.json").read_text())
    gt = json.loads((sequence_ds / "train_pbr" / "000000" / "scene_gt.json").read_text())
    assert st["frames"] == list(range(8)) and st["trajectory"] == "approach"
    assert len(st["tracks"]) == len(gt["0"]) and all(len(gt[k]) == len(gt["0"]) for k in gt)
    assert validate_dataset(sequence_ds).findings == []  # incl. the static-world check across frames
    cams = json.loads((sequence_ds / "train_pbr" / "000000" / "scene_camera.json").read_text())
    centre = np.mean([np.array(g["cam_t_m2c"]) for g in gt["0"]], 0)
    assert np.linalg.norm(centre) > np.mean([np.linalg.norm(g["cam_t_m2c"]) for g in gt["7"]]) - 1e-6
    assert len(cams) == 8


def test_track_command_and_tracking_eval(sequence_ds, tmp_path, capsys):
    out = tmp_path / "tracks"
    assert main(["track", str(sequence_ds), "--split", "train_pbr", "--from-gt", "--out", str(out),
                 "--render-video", str(tmp_path / "video")]) == 0
    line = capsys.readouterr().out
    assert "tracked 2 sequences, 16 frames" in line
    # every frame's mode and harvest order, recomputed by the rule written out here from the tracks in the
    # file (class, t); the tracks' classes against the visible ground truth (exact GT boxes: no false track)
    counts: dict = {}
    for sid in (0, 1):
        sd = sequence_ds / "train_pbr" / f"{sid:06d}"
        gt = json.loads((sd / "scene_gt.json").read_text())
        info = json.loads((sd / "scene_gt_info.json").read_text())
        modes = json.loads((out / "train_pbr" / f"{sid:06d}_modes.json").read_text())
        assert [m["im_id"] for m in modes] == list(range(8))
        for m in modes:
            tracks = m["tracks"]
            im = str(m["im_id"])
            visible = Counter(g["obj_id"] for g, i in zip(gt[im], info[im]) if i["visib_fract"] >= 0.1)
            assert not Counter(tr["obj_id"] for tr in tracks.values()) - visible  # each track a visible fruit
            ripe = sorted((float(np.linalg.norm(tr["t_mm"])), int(i)) for i, tr in tracks.items() if tr["obj_id"] == 1)
            if not tracks:
                want = NO_FRUIT
            elif not ripe:
                want = GREEN
            else:
                want = HARVEST if ripe[0][0] <= 300.0 else NAVIGATION
            assert m["mode"] == want, (sid, m)
            assert m["harvest_order"] == ([i for _, i in ripe] if want == HARVEST else [])
            if ripe:
                assert m["nearest_ripe_mm"] == pytest.approx(ripe[0][0], abs=0.02)  # t_mm has 2 decimals
            counts[want] = counts.get(want, 0) + 1
    assert counts.get(HARVEST) and counts.get(NAVIGATION)  # the approach crosses the 30 cm switch
    assert line.splitlines()[0].split("modes: ")[1] == ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    assert (tmp_path / "video" / "000000.gif").exists() and (tmp_path / "video" / "000000_000000.png").exists()
    assert main(["eval", "tracking", str(out), "--dataset", str(sequence_ds), "--split", "train_pbr", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["overall"]
    # exact GT boxes: every visible fruit is tracked from its first frame (SORT shows all tracks in the
    # first min_hits frames), with the right identity
    assert rep["num_switches"] == 0 and rep["num_false_positives"] == 0
    assert rep["idf1"] > 0.8 and rep["mota"] > 0.7
    assert main(["track", str(sequence_ds), "--split", "train_pbr", "--from-gt", "--out", str(out), "--drop", "1.5"]) == 2


def test_the_public_face_resolves_to_the_defining_modules():
    import hwangmod.track as track
    from hwangmod.track import harvest, sort

    public = {"Sort": sort, "Tracks": sort, "TrackInputError": sort, "HarvestPlanner": harvest, "plan_frame": harvest}
    assert {n for n in dir(track) if not n.startswith("__")} == set(public)
    assert all(getattr(track, n) is getattr(m, n) for n, m in public.items())
    with pytest.raises(AttributeError):
        track.ReferenceSort  # noqa: B018  (the oracle lives in tests/, not in the package)
