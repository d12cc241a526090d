"""Benchmark: SORT frames/s with 10 and 50 objects per frame on one core, vectorised vs the published code.

Candidate: :class:`hwangmod.track.sort.Sort` (all tracks in arrays). Reference:
:class:`hwangmod.track.reference.ReferenceSort`, upstream SORT (abewley/sort) as published: one
filterpy-style Kalman object per track and upstream's vectorised ``iou_batch``. With ``--filterpy DIR``
(a folder holding the filterpy package, e.g. ``pip install --no-deps --target DIR filterpy``) the reference
also runs with filterpy's own KalmanFilter objects, i.e. exactly upstream's code path.
Both run the SAME frames with the SAME number of repeats, interleaved (candidate, reference, candidate, ...)
in one process; the first repeat checks that they give the same tracks. Every rate is reported as
min / median / max over the repeats, none as best-of-N; the speed-up is the ratio of the medians, with the
range of per-repeat ratios.
Sequences: objects moving at constant velocity with 1 px box noise and 2 % missed detections.
Also the harvest planner per frame, and peak memory of a 10,000-frame sequence.
Run: .venv/bin/python bench/track.py [--frames 3000] [--repeats 5] [--filterpy DIR]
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
from _common import report, spread  # noqa: E402


def sequence(n_obj, frames, seed):
    """Detections (frames of (N, 4) [x1, y1, x2, y2] px) of n_obj boxes at constant velocity."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(50, 550, (n_obj, 2))
    v = rng.normal(0, 3, (n_obj, 2))
    wh = rng.uniform(20, 60, (n_obj, 2))
    out = []
    for _ in range(frames):
        c += v
        b = np.hstack([c - wh / 2, c + wh / 2]) + rng.normal(0, 1.0, (n_obj, 4))
        out.append(b[rng.random(n_obj) > 0.02])
    return out


def run_once(tracker, seq, keep=False):
    """-> (frames/s, per-frame outputs as (ids, boxes) if keep)."""
    outs = []
    t0 = time.perf_counter()
    for d in seq:
        r = tracker.update(d)
        if keep:
            outs.append(r)
    return len(seq) / (time.perf_counter() - t0), outs


def _same_tracks(cand, ref):
    for a, b in zip(cand, ref):
        if not (np.array_equal(a.ids, b[:, 4].astype(int)) and np.allclose(a.boxes, b[:, :4], rtol=1e-9, atol=1e-6)):
            return False
    return True


def compare(makers: dict, seq, repeats: int) -> dict:
    """Interleaved repeats of every tracker on the same frames -> {name: [fps per repeat]}."""
    rates = {k: [] for k in makers}
    first = {}
    for rep in range(repeats):
        for name, make in makers.items():
            fps, outs = run_once(make(), seq, keep=rep == 0)
            rates[name].append(fps)
            if rep == 0:
                first[name] = outs
    cand = first.pop("vectorised")
    for name, outs in first.items():
        if not _same_tracks(cand, outs):
            sys.exit(f"bench/track.py: {name} gave other tracks than the vectorised Sort")
    return rates


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=3000, help="frames with 10 objects (a third of it with 50)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--filterpy", default="", help="folder holding the filterpy package (optional)")
    a = ap.parse_args()
    from hwangmod.track.harvest import HarvestPlanner
    from hwangmod.track.reference import ReferenceSort
    from hwangmod.track.sort import Sort

    makers = {"vectorised": Sort, "reference": ReferenceSort}
    if a.filterpy:
        sys.path.insert(0, a.filterpy)
        from filterpy.kalman import KalmanFilter as FilterpyKF

        makers["reference_filterpy"] = lambda: ReferenceSort(kalman=FilterpyKF)
    rows = []
    raw = {}
    for n in (10, 50):
        seq = sequence(n, a.frames if n == 10 else a.frames // 3, seed=n)
        rates = compare(makers, seq, a.repeats)
        raw[n] = rates
        v = rates["vectorised"]
        for name, r in rates.items():
            s = spread(r)
            ratios = [x / y for x, y in zip(v, r)]
            rows.append({"what": f"Sort.update, {n} objects/frame", "tracker": name, "frames": len(seq),
                         "repeats": s["runs"], "min_fps": s["min"], "median_fps": s["median"], "max_fps": s["max"],
                         "speedup_of_medians": statistics.median(v) / s["median"],
                         "speedup_range": f"{min(ratios):.2f}-{max(ratios):.2f}"})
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
    rows.append({"what": "HarvestPlanner.step, 10 fruit", "tracker": "-", "frames": 20000, "repeats": s["runs"],
                 "min_fps": s["min"], "median_fps": s["median"], "max_fps": s["max"], "speedup_of_medians": "",
                 "speedup_range": ""})
    seq = sequence(10, 10000, seed=1)
    tracemalloc.start()
    tr = Sort()
    for d in seq:
        tr.update(d)
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    print(f"peak traced memory, 10,000 frames x 10 objects: {peak:.3f} MB")
    report("track", rows, meta={"peak_traced_mb_10000_frames_10_objects": peak, "fps_per_repeat": raw})


if __name__ == "__main__":
    main()
