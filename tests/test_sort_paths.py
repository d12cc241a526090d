"""SORT on every path against the published code: the numpy and the compiled kernel of
hwangmod.track.sort.Sort and the drop-in hwangmod.track.sort_compat.Sort, each against
sort_reference.ReferenceSort (tests/sort_reference.py: abewley/sort operation for operation, filterpy's arithmetic) on
random and MOT15-like sequences; the compiled and numpy paths bit for bit; the fallback when no compiler
works; shape errors; the faithful filterpy filter by hand."""

import numpy as np
import pytest
import sort_reference
from mot_sequences import MAX_DETS, MIN_DETS, MOT15_TRAIN_FRAMES, mot15_like, mot_like_sequence
from sort_reference import FilterpyKalmanFilter, LeanKalmanFilter, ReferenceSort

from hwangmod.core.errors import HwangmodError
from hwangmod.track import kernel, sort_compat
from hwangmod.track.sort import Sort, TrackInputError


def _compiled_or_skip():
    if kernel.load() is None:
        pytest.skip(f"no compiled kernel here: {kernel.status()}")


@pytest.fixture(params=["numpy", "c"])
def sort_kernel(request):
    if request.param == "c":
        _compiled_or_skip()
    return request.param


def _random_sequence(n_obj, frames, seed, drop=0.1, noise=2.0):
    rng = np.random.default_rng(seed)
    c = rng.uniform(50, 550, (n_obj, 2))
    v = rng.normal(0, 3, (n_obj, 2))
    wh = rng.uniform(20, 60, (n_obj, 2))
    out = []
    for _ in range(frames):
        c += v
        b = np.hstack([c - wh / 2, c + wh / 2]) + rng.normal(0, noise, (n_obj, 4))
        out.append(b[rng.random(n_obj) > drop])
    return out


def _same(tracks, ref):
    assert np.array_equal(tracks.ids, ref[:, 4].astype(int))
    assert np.allclose(tracks.boxes, ref[:, :4], rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("n_obj,seed,max_age,min_hits", [(5, 0, 1, 3), (20, 1, 1, 3), (30, 2, 3, 1),
                                                         pytest.param(50, 50, 1, 3, marks=pytest.mark.slow)])
def test_same_tracks_as_the_published_code(n_obj, seed, max_age, min_hits, sort_kernel):
    a, b = Sort(max_age, min_hits, kernel=sort_kernel), ReferenceSort(max_age, min_hits)
    frames = 1600 if n_obj == 50 else 300
    for d in _random_sequence(n_obj, frames, seed):
        _same(a.update(d), b.update(d))


SHORT = {k: MOT15_TRAIN_FRAMES[k] for k in ("TUD-Campus", "KITTI-17", "TUD-Stadtmitte")}


def test_mot15_like_sequences_have_the_published_shape():
    seqs = mot15_like(frames=SHORT)
    assert {k: len(v) for k, v in seqs.items()} == SHORT and sum(MOT15_TRAIN_FRAMES.values()) == 5500
    n = [len(d) for v in seqs.values() for d in v]
    assert min(n) >= MIN_DETS and max(n) <= MAX_DETS and max(n) - min(n) >= 10
    d = seqs["TUD-Campus"][0]
    assert d.shape[1] == 5 and (d[:, 2] > d[:, 0]).all() and (d[:, 3] > d[:, 1]).all()
    assert all(np.array_equal(x, y) for x, y in zip(mot_like_sequence(20, 3), mot_like_sequence(20, 3)))


@pytest.mark.parametrize("max_age,min_hits", [(1, 3), (3, 1)])
def test_every_path_gives_the_published_tracks_on_mot15_like_data(max_age, min_hits, sort_kernel):
    n_lsa = 0
    for dets in mot15_like(frames=SHORT).values():
        a, b = Sort(max_age, min_hits, kernel=sort_kernel), ReferenceSort(max_age, min_hits)
        sort_compat.KalmanBoxTracker.count = 0
        c = sort_compat.Sort(max_age, min_hits, kernel=sort_kernel)
        for d in dets:
            ref = b.update(d)
            _same(a.update(d[:, :4]), ref)
            out = c.update(d)
            assert out.shape == ref.shape and out.dtype == ref.dtype and np.array_equal(out[:, 4], ref[:, 4])
            assert np.allclose(out[:, :4], ref[:, :4], rtol=1e-9, atol=1e-6)
            n_lsa += len(b.trackers) > 1
    assert n_lsa > 100  # crowded enough that the Hungarian branch runs


def test_compiled_and_numpy_paths_agree_bit_for_bit_with_classes_scores_translations():
    _compiled_or_skip()
    rng = np.random.default_rng(5)
    a, b = Sort(max_age=2, min_hits=2, kernel="numpy"), Sort(max_age=2, min_hits=2, kernel="c")
    for k, d in enumerate(_random_sequence(15, 200, 9, drop=0.2, noise=3.0)):
        if k % 50 == 7:
            d = np.vstack([d, [[100.0, 100.0, 100.0, 140.0]]])  # zero width: area 0, NaN prediction later
        if k == 100:  # settings changed on the way are read by both paths
            a.iou_threshold = b.iou_threshold = 0.5
            a.t_alpha = b.t_alpha = 0.3
        cls, sc, t = rng.integers(1, 3, len(d)), rng.random(len(d)), rng.normal(500, 50, (len(d), 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            ta, tb = a.update(d, sc, cls, t), b.update(d, sc, cls, t)
        for f in ("boxes", "ids", "classes", "t", "scores"):
            assert np.array_equal(getattr(ta, f), getattr(tb, f), equal_nan=f != "ids"), (k, f)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.P, b.P) and np.array_equal(a.ids, b.ids)


def test_faithful_filter_is_filterpy_arithmetic_and_matches_the_lean_one():
    F, H = np.eye(7), np.eye(4, 7)
    F[0, 4] = F[1, 5] = F[2, 6] = 1
    kf = FilterpyKalmanFilter(dim_x=7, dim_z=4)
    kf.F, kf.H = F, H
    kf.x[:4, 0] = [1.0, 2.0, 300.0, 0.5]
    kf.predict()
    assert np.array_equal(kf.x_prior, kf.x) and kf.x_prior is not kf.x
    z = np.array([1.5, 2.5, 310.0, 0.45])
    P = kf.P.copy()
    kf.update(z)  # a flat z becomes a column, as filterpy's reshape_z does
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.eye(4))
    assert np.allclose(kf.K, K) and np.allclose(kf.x[:, 0], F @ np.r_[1.0, 2.0, 300.0, 0.5, 0, 0, 0] + K @ (z - H @ F @ np.r_[1.0, 2.0, 300.0, 0.5, 0, 0, 0]))
    assert kf.z.shape == (4, 1) and np.array_equal(kf.x_post, kf.x)
    with pytest.raises(ValueError):
        kf.update(np.zeros(3))
    seq = _random_sequence(10, 60, 4)
    runs = []
    for kalman in (FilterpyKalmanFilter, LeanKalmanFilter):  # one after the other: the tracker counter is class-wide
        r = ReferenceSort(kalman=kalman)
        runs.append([r.update(d) for d in seq])
    for ra, rb in zip(*runs):
        assert np.array_equal(ra[:, 4], rb[:, 4]) and np.allclose(ra, rb, rtol=1e-12)


def test_compat_mirrors_the_published_api_and_id_counter():
    sort_compat.KalmanBoxTracker.count = 0
    s = sort_compat.Sort()
    assert s.update().shape == (0, 5) and s.update(np.empty((0, 5))).shape == (0, 5) and s.frame_count == 2
    dets = np.array([[10.0, 10.0, 50.0, 90.0, 0.9], [200.0, 50.0, 240.0, 130.0, 0.8]])
    out = s.update(dets)
    assert out.shape == (2, 5) and out.dtype == float and out[:, 4].tolist() == [2.0, 1.0]  # newest first
    assert np.allclose(out[:, :4], dets[::-1, :4])  # a new track reports its detection
    # as upstream, only the first four columns count: (N, 4) and (N, 6) [.., score, class] give the same tracks
    runs = []
    for cols in (4, 5, 6):
        sort_compat.KalmanBoxTracker.count = 0
        u = sort_compat.Sort()
        runs.append([u.update(np.hstack([d, np.ones((len(d), 2))])[:, :cols]) for d in _random_sequence(5, 20, 1)])
    assert all(np.array_equal(x, y) for r in runs[1:] for x, y in zip(runs[0], r))
    sort_compat.KalmanBoxTracker.count = 2
    # a second Sort goes on numbering where the first stopped, as upstream's class-wide counter does
    n_first = sort_compat.KalmanBoxTracker.count
    seq = _random_sequence(8, 40, 11)
    ref = ReferenceSort()  # resets the reference's counter ...
    sort_reference.KalmanBoxTracker.count = n_first  # ... so continue it as upstream would
    t = sort_compat.Sort()
    for d in seq:
        r, o = ref.update(d), t.update(np.hstack([d, np.ones((len(d), 1))]))
        assert np.array_equal(o[:, 4], r[:, 4]) and np.allclose(o[:, :4], r[:, :4], rtol=1e-9, atol=1e-6)
    assert o[:, 4].min() > n_first
    sort_compat.KalmanBoxTracker.count = 0
    assert sort_compat.Sort().update(dets)[:, 4].tolist() == [2.0, 1.0]


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 3)), np.zeros((2, 5, 1)), [[1.0, 2.0]]])
def test_wrong_shapes_raise_a_clear_error(bad, sort_kernel):
    shape = np.shape(bad)
    with pytest.raises(TrackInputError, match=str(shape).replace("(", r"\(").replace(")", r"\)")) as e:
        sort_compat.Sort(kernel=sort_kernel).update(bad)
    assert isinstance(e.value, ValueError) and isinstance(e.value, HwangmodError)
    with pytest.raises(ValueError, match="expected \\(N, 4\\)"):
        Sort(kernel=sort_kernel).update(bad)
    with pytest.raises(ValueError, match=r"expected \(N, 4\)"):  # the old reshape(-1, 4) made (N, 5) wrong boxes
        Sort(kernel=sort_kernel).update(np.zeros((4, 5)))
    s = Sort(kernel=sort_kernel)
    with pytest.raises(ValueError, match="scores has shape"):
        s.update(np.zeros((2, 4)) + [0, 0, 1, 1], scores=[0.5])
    with pytest.raises(ValueError, match="t has shape"):
        s.update(np.zeros((2, 4)) + [0, 0, 1, 1], t=np.zeros((2, 2)))
    assert len(s.update([])) == 0 and len(s.update(np.zeros((0, 4)))) == 0


def test_without_a_compiler_auto_falls_back_to_numpy(monkeypatch, tmp_path):
    saved = dict(kernel._CACHE)
    kernel._CACHE.clear()
    monkeypatch.setenv("HWANGMOD_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    try:
        assert kernel.load() is None and kernel.status().startswith("numpy")
        s = Sort()
        assert s._run is None
        seq = _random_sequence(6, 30, 2)
        ref = ReferenceSort()
        for d in seq:
            _same(s.update(d), ref.update(d))
        with pytest.raises(HwangmodError, match="kernel 'c' unavailable"):
            Sort(kernel="c")
        monkeypatch.setenv("HWANGMOD_SORT_KERNEL", "fortran")
        with pytest.raises(HwangmodError, match="none of"):
            Sort()
    finally:
        kernel._CACHE.clear()
        kernel._CACHE.update(saved)


@pytest.mark.parametrize("max_id_threshold", [None, 12])
def test_compat_confirmed_ids_mirror_upstreams_id_management(max_id_threshold, sort_kernel):
    for dets in mot15_like(frames=SHORT).values():
        ref = ReferenceSort(ids="confirmed", max_id_threshold=max_id_threshold)
        c = sort_compat.Sort(max_id_threshold=max_id_threshold, ids="confirmed", kernel=sort_kernel)
        reported = set()  # inner tracks ever reported
        for d in dets:
            r, o = ref.update(d), c.update(d)
            assert np.array_equal(o[:, 4], r[:, 4]) and np.allclose(o[:, :4], r[:, :4], rtol=1e-9, atol=1e-6)
            assert max_id_threshold or len(set(o[:, 4])) == len(o)  # (past a full threshold, upstream repeats 1)
            reported |= set(c._given)
            assert o[:, 4].max(initial=1) <= (max_id_threshold or np.inf)
        assert c.active_ids == ref.active_ids
        if max_id_threshold:
            assert len(reported) > max_id_threshold  # so ids were freed and handed out again
    # "confirmed" numbers reported tracks 1, 2, 3 ... without the gaps "created" leaves for tentative tracks
    a, b = sort_compat.Sort(ids="confirmed"), sort_compat.Sort()
    ids_a, ids_b = set(), set()
    for d in mot15_like(frames={"TUD-Campus": 71})["TUD-Campus"]:
        ids_a |= set(a.update(d)[:, 4].tolist())
        ids_b |= set(b.update(d)[:, 4].tolist())
    assert sorted(ids_a) == list(range(1, len(ids_a) + 1)) and max(ids_b) > len(ids_b)
    with pytest.raises(ValueError, match="none of"):
        sort_compat.Sort(ids="sometimes")


def test_compiled_buffers_grow_with_a_crowded_frame():
    _compiled_or_skip()
    rng = np.random.default_rng(8)
    a, b = Sort(min_hits=1, kernel="numpy"), Sort(min_hits=1, kernel="c")
    c = rng.uniform(0, 2000, (300, 2))
    for k, n in enumerate([5, 300, 280, 10, 0, 300, 3]):  # past the kernel's first 64 rows, then back
        d = np.hstack([c[:n] - 10, c[:n] + 10]) + rng.normal(0, 0.5, (n, 4)) + k
        ta, tb = a.update(d), b.update(d)
        assert np.array_equal(ta.ids, tb.ids) and np.array_equal(ta.boxes, tb.boxes)
        assert np.array_equal(a.x, b.x) and len(a) == len(b)
    assert b._run.cap >= 580 and len(tb) == 3
