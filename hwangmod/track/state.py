"""The packed per-track state of :class:`hwangmod.track.sort.Sort`, in one home: the column layout of the
float and integer rows and SORT's filter constants. The numpy path (:mod:`hwangmod.track.sort`) indexes
with these names; the compiled kernel (:mod:`hwangmod.track.kernel`) passes the same values to its C
source (``sort_kernel.c``) as ``-D`` flags, so the two cannot disagree on a column.

Rows: one of ``N_COLS`` doubles and one of ``N_INT`` int64 per track. Boxes [x1, y1, x2, y2] px; the state
is SORT's [u, v, s, r] (box centre px, area px², aspect w/h) and rates per frame; translations camera
frame mm. Imports numpy only.
"""

from __future__ import annotations

import numpy as np

# filterpy's matrices as SORT sets them. F couples (u, u̇), (v, v̇), (s, ṡ); H observes u, v, s, r; P0, Q, R
# are diagonal. So P stays block-diagonal: a 2x2 block for (u, u̇), the same for (v, v̇) (identical noise,
# identical start), a 2x2 block for (s, ṡ) and a scalar for r. The filter runs those blocks in closed
# form, which is the full 7x7 filter exactly (zeros stay zeros), at a fraction of the cost.
Q_POS, Q_VEL, Q_SVEL = 1.0, 0.01, 0.0001  # Q = diag(1, 1, 1, 1, .01, .01, 1e-4)
R_POS, R_SHAPE = 1.0, 10.0  # R = diag(1, 1, 10, 10)
P0_POS, P0_VEL = 10.0, 10000.0  # P0 = diag(10, 10, 10, 10, 1e4, 1e4, 1e4)
# Four uniform 2x2 blocks side by side, one per measured quantity u, v, s, r, each [[pa, pb], [pb, pc]]
# over (value, rate); r has no rate, which the same formulas give with pb = pc = 0 and no rate noise.
QA = np.array([Q_POS, Q_POS, Q_POS, Q_POS])
QC = np.array([Q_VEL, Q_VEL, Q_SVEL, 0.0])
RB = np.array([R_POS, R_POS, R_SHAPE, R_SHAPE])

# Column layout of the per-track float state (one row per track, one gather / scatter per update): values
# u, v, s, r and rates u̇, v̇, ṡ, 0; per quantity the covariance block [[pa, pb], [pb, pc]]; translation t
# (mm) and its rate per frame; the last matched detection's score. The kernel assumes these widths (4, 4,
# 4, 4, 4, 3, 3, 1).
POS, VEL, PA, PB, PC, T, TV, SCORE = slice(0, 4), slice(4, 8), slice(8, 12), slice(12, 16), slice(16, 20), \
    slice(20, 23), slice(23, 26), 26
N_COLS = 27
# integer state: id, hits, hit streak, frames since update, class (obj_id), has-translation
ID, HITS, STREAK, SINCE, CLS, HAS_T = range(6)
N_INT = 6
