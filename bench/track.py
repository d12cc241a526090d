"""Benchmark: SORT frames/s on MOT15-like sequences on one core, hwangmod against the published code.

Sequences: ``mot15_like`` of tests/mot_sequences.py (bench data, not in the package), 11 sequences with
MOT15's train frame counts (5,500 frames), 5-30 detections per frame (people entering and leaving, missed
detections, false positives), generated deterministically (no MOT data is read or downloaded).

Trackers, each given a fresh instance per sequence as the published ``sort.py`` main loop does:
- ``hwangmod compiled``: :class:`hwangmod.track.sort.Sort` with ``kernel="c"`` (the compiled frame);
- ``hwangmod numpy``: the same class, ``kernel="numpy"`` (the pure-numpy path);
- ``sort_compat``: the drop-in :class:`hwangmod.track.sort_compat.Sort`, fed the (N, 5) detections;
- ``published``: ``ReferenceSort`` of tests/sort_reference.py (the test oracle), abewley/sort's ``Sort``
  operation for operation with filterpy 1.4.5's ``KalmanFilter`` arithmetic and book-keeping (filterpy is
  not installed);
- ``published, lean filter``: the same without filterpy's copies (the faster, earlier baseline);
- with ``--filterpy DIR`` (a folder holding the filterpy package) also filterpy's own objects.
All run the SAME frames for the SAME number of repeats, interleaved sequence by sequence in one process
pinned to one CPU (``sched_setaffinity``, ``OMP_NUM_THREADS=1``). Rates are frames per second of the
process's CPU time (``time.process_time``: on a shared machine it leaves out the time other processes held
the core); the per-repeat ratios of wall-clock rates are reported beside them. The first repeat checks that every tracker gives the
published code's tracks (ids exactly, boxes to 1e-9) and that the compiled and numpy paths agree bit for
bit. Rates are min / median / max over the repeats; a speed-up is the ratio of the medians, with the range
of the per-repeat ratios. ``--profile`` prints where the numpy path spends its time.
Run: .venv/bin/python bench/track.py [--repeats 5] [--filterpy DIR] [--profile]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the oracle and the sequences
from _common import report, spread  # noqa: E402

PUBLISHED = "published"


def run_seq(make, dets, boxes_only: bool, keep=False):
    """One sequence on a fresh tracker -> (CPU s, wall s, per-frame (ids, boxes) if keep)."""
    tr = make()
    if boxes_only:
        dets = [d[:, :4] for d in dets]
    outs = []
    c0, w0 = time.process_time(), time.perf_counter()
    for d in dets:
        r = tr.update(d)
        if keep:
            outs.append(r)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return cpu, wall, [(r.ids, r.boxes) if hasattr(r, "ids") else (r[:, 4].astype(int), r[:, :4]) for r in outs]


def same_tracks(a, b, exact=False) -> bool:
    for (ia, ba), (ib, bb) in zip(a, b, strict=True):
        if not np.array_equal(ia, ib):
            return False
        if not (np.array_equal(ba, bb) if exact else np.allclose(ba, bb, rtol=1e-9, atol=1e-6)):
            return False
    return True


def compare(trackers: dict, seqs, repeats: int) -> tuple[dict, dict]:
    """Repeats of every tracker on the same frames, interleaved sequence by sequence (so that a change of
    load on the shared machine hits all of them alike) -> ({name: [frames/s of CPU time per repeat]},
    {name: [frames/s of wall time per repeat]})."""
    cpu_rates, wall_rates = {k: [] for k in trackers}, {k: [] for k in trackers}
    n_frames = sum(len(v) for v in seqs.values())
    for rep in range(repeats):
        cpu, wall, first = dict.fromkeys(trackers, 0.0), dict.fromkeys(trackers, 0.0), {k: [] for k in trackers}
        for dets in seqs.values():
            for name, (make, boxes_only) in trackers.items():
                c, w, outs = run_seq(make, dets, boxes_only, keep=rep == 0)
                cpu[name] += c
                wall[name] += w
                first[name] += outs
        for name in trackers:
            cpu_rates[name].append(n_frames / cpu[name])
            wall_rates[name].append(n_frames / wall[name])
        if rep == 0:
            for name, outs in first.items():
                if name != PUBLISHED and not same_tracks(outs, first[PUBLISHED]):
                    sys.exit(f"bench/track.py: {name} gave other tracks than the published code")
            if "hwangmod compiled" in first and not same_tracks(first["hwangmod compiled"], first["hwangmod numpy"], exact=True):
                sys.exit("bench/track.py: the compiled and numpy paths differ")
            print("same tracks and ids as the published code: every tracker", flush=True)
        print(f"repeat {rep + 1}/{repeats} (frames/s, CPU time): "
              + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in cpu_rates.items()), flush=True)
    return cpu_rates, wall_rates


def profile_numpy(seqs) -> None:
    import cProfile
    import pstats

    from hwangmod.track.sort import Sort

    def go():
        for dets in seqs.values():
            tr = Sort(kernel="numpy")
            for d in dets:
                tr.update(d[:, :4])

    prof = cProfile.Profile()
    prof.runcall(go)
    pstats.Stats(prof).sort_stats("tottime").print_stats(12)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--filterpy", default="", help="folder holding the filterpy package (optional)")
    ap.add_argument("--profile", action="store_true", help="print the numpy path's profile")
    a = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from mot_sequences import mot15_like
    from sort_reference import LeanKalmanFilter, ReferenceSort

    from hwangmod.track import kernel, sort_compat
    from hwangmod.track.harvest import HarvestPlanner
    from hwangmod.track.sort import Sort

    def compat():
        sort_compat.KalmanBoxTracker.count = 0  # ids from 1 per sequence, as ReferenceSort numbers them
        return sort_compat.Sort()

    trackers = {PUBLISHED: (ReferenceSort, False),
                "published, lean filter": (lambda: ReferenceSort(kalman=LeanKalmanFilter), False)}
    if a.filterpy:
        sys.path.insert(0, a.filterpy)
        from filterpy.kalman import KalmanFilter as FilterpyKF

        trackers["published, filterpy objects"] = (lambda: ReferenceSort(kalman=FilterpyKF), False)
    if kernel.load() is not None:
        trackers["hwangmod compiled"] = (lambda: Sort(kernel="c"), True)
    trackers["hwangmod numpy"] = (lambda: Sort(kernel="numpy"), True)
    trackers["sort_compat"] = (compat, False)
    seqs = mot15_like()
    n_frames = sum(len(v) for v in seqs.values())
    n_dets = [len(d) for v in seqs.values() for d in v]
    print(f"{len(seqs)} MOT15-like sequences, {n_frames} frames, {min(n_dets)}-{max(n_dets)} detections per frame "
          f"(mean {np.mean(n_dets):.1f}); kernel: {kernel.status()}", flush=True)
    rates, wall = compare(trackers, seqs, a.repeats)
    base, wbase = rates[PUBLISHED], wall[PUBLISHED]
    rows = []
    for name, r in rates.items():
        s = spread(r)
        ratios = [x / y for x, y in zip(r, base)]
        wratios = [x / y for x, y in zip(wall[name], wbase)]
        rows.append({"what": f"update, MOT15-like ({n_frames} frames)", "tracker": name, "repeats": s["runs"],
                     "min_fps": s["min"], "median_fps": s["median"], "max_fps": s["max"],
                     "speedup_vs_published": s["median"] / statistics.median(base),
                     "speedup_range": f"{min(ratios):.1f}-{max(ratios):.1f}",
                     "wall_speedup_range": f"{min(wratios):.1f}-{max(wratios):.1f}"})
    planner = HarvestPlanner()
    rng = np.random.default_rng(0)
    cls, tt = rng.integers(1, 3, 10), rng.uniform(100, 900, (10, 3))
    hp = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        for _ in range(20000):
            planner.step(cls, tt)
        hp.append(20000 / (time.perf_counter() - t0))
    s = spread(hp)
    rows.append({"what": "HarvestPlanner.step, 10 fruit", "tracker": "-", "repeats": s["runs"], "min_fps": s["min"],
                 "median_fps": s["median"], "max_fps": s["max"], "speedup_vs_published": "", "speedup_range": "",
                 "wall_speedup_range": ""})
    peaks = {}
    for name in ("c", "numpy"):
        if name == "c" and kernel.load() is None:
            continue
        tracemalloc.start()
        for dets in seqs.values():
            tr = Sort(kernel=name)
            for d in dets:
                tr.update(d[:, :4])
        peaks[name] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    print("peak traced memory over the 5,500 frames: " + ", ".join(f"{k} {v:.3f} MB" for k, v in peaks.items()))
    report("track", rows, meta={"peak_traced_mb": peaks, "cpu_fps_per_repeat": rates, "wall_fps_per_repeat": wall,
                                "kernel": kernel.status(),
                                "frames": n_frames, "detections_per_frame": [min(n_dets), max(n_dets), float(np.mean(n_dets))]})
    if a.profile:
        profile_numpy(seqs)


if __name__ == "__main__":
    main()
