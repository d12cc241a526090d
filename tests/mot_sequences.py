"""MOT15-like detection sequences, generated deterministically (no MOT data on disk is needed).

The SORT benchmark (bench/track.py) and the equivalence tests (tests/test_sort_paths.py) run on these;
bench data, not product code, so it lives under tests/ and ships in no wheel. The shape follows the MOT15 training set that
SORT was published on: 11 sequences with MOT15's frame counts (5,500 frames in all), 5-30 detections per
frame, pedestrians (aspect w/h about 0.41, heights 40-300 px) entering and leaving, detector noise
proportional to box size, missed detections and false positives. Detections are ``(N, 5)`` arrays
``[x1, y1, x2, y2, score]`` (px, continuous coordinates), as the published SORT's ``update`` takes them.
"""

from __future__ import annotations

import numpy as np

# frames per sequence of the MOT15 training set (2DMOT2015 train), 5,500 in all
MOT15_TRAIN_FRAMES = {
    "ADL-Rundle-6": 525, "ADL-Rundle-8": 654, "ETH-Bahnhof": 1000, "ETH-Pedcross2": 837, "ETH-Sunnyday": 354,
    "KITTI-13": 340, "KITTI-17": 145, "PETS09-S2L1": 795, "TUD-Campus": 71, "TUD-Stadtmitte": 179,
    "Venice-2": 600,
}
MIN_DETS, MAX_DETS = 5, 30


def mot_like_sequence(frames: int, seed: int, crowd: float = 15.0, width: float = 1920.0,
                      height: float = 1080.0) -> list[np.ndarray]:
    """``frames`` frames of detections ``(N, 5)`` [x1, y1, x2, y2, score], ``MIN_DETS <= N <= MAX_DETS``, of
    about ``crowd`` people walking through a ``width`` x ``height`` image; the same seed, the same frames."""
    rng = np.random.default_rng(seed)

    def born(k):
        h = rng.uniform(40.0, 300.0, k)
        return np.column_stack([rng.uniform(0, width, k), rng.uniform(0.3 * height, height, k), h,
                                rng.normal(0.0, 3.0, k), rng.normal(0.0, 0.5, k)])  # u, v (feet), h, u̇, v̇

    people = born(int(crowd))
    out = []
    for _ in range(frames):
        people[:, 0] += people[:, 3]
        people[:, 1] += people[:, 4]
        people[:, 2] *= 1.0 + rng.normal(0.0, 0.003, len(people))
        inside = (people[:, 0] > -50) & (people[:, 0] < width + 50) & (rng.random(len(people)) > 1 / 150)
        people = np.vstack([people[inside], born(rng.poisson(max(crowd - inside.sum(), 0.0) * 0.1 + 0.1))])
        seen = people[rng.random(len(people)) > 0.15]  # missed detections
        h = seen[:, 2]
        w = 0.41 * h
        box = np.column_stack([seen[:, 0] - w / 2, seen[:, 1] - h, seen[:, 0] + w / 2, seen[:, 1]])
        box += rng.normal(0.0, 1.0, box.shape) * (0.03 * h)[:, None]
        fp = rng.poisson(1.0)  # false positives: boxes anywhere
        fh = rng.uniform(40.0, 200.0, fp)
        fx, fy = rng.uniform(0, width, fp), rng.uniform(0, height, fp)
        box = np.vstack([box, np.column_stack([fx, fy, fx + 0.41 * fh, fy + fh])])
        if len(box) < MIN_DETS:
            extra = MIN_DETS - len(box)
            eh = rng.uniform(40.0, 200.0, extra)
            ex, ey = rng.uniform(0, width, extra), rng.uniform(0, height, extra)
            box = np.vstack([box, np.column_stack([ex, ey, ex + 0.41 * eh, ey + eh])])
        box = box[rng.permutation(len(box))[:MAX_DETS]]
        out.append(np.column_stack([box, rng.uniform(0.3, 1.0, len(box))]))
    return out


def mot15_like(seed: int = 0, frames: dict | None = None) -> dict[str, list[np.ndarray]]:
    """{sequence name: frames of (N, 5) detections} with MOT15's names and frame counts (or ``frames``)."""
    frames = MOT15_TRAIN_FRAMES if frames is None else frames
    return {name: mot_like_sequence(n, seed * 1000 + k, crowd=6.0 + 3.0 * (k % 8))
            for k, (name, n) in enumerate(frames.items())}
