"""Near-rotations: how far a stored ``cam_R_m2c`` is from a rotation, and the nearest rotation to it.

BOP files store rotations as 9 decimal numbers. hwangmod writes them with full float precision (proper
rotations to ~1e-16); other tools round them (LM-O's ground truth is written with a few decimals, and
some of its matrices deviate from a rotation by up to ~1.4e-2: det up to 1.0137). The rules, in one place:

* :func:`deviation` = ``max(max |R Rᵀ − I|, |det R − 1|)``, the one number every message states;
* ``deviation <= STRICT_TOL`` (1e-4): a rotation, for every reader (hwangmod's exact rule);
* ``deviation <= NEAR_TOL`` (0.05): a *near-rotation*, accepted in datasets hwangmod did not write.
  Readers that need a rotation (eval, export, BopDataset) replace it by :func:`nearest` (the SVD
  projection onto SO(3), the closest rotation in the Frobenius norm) and say how many they replaced;
  ``validate`` reports them as one warning per split (count and worst value). 0.05 admits LM-O's worst
  matrix with room and still refuses a scale leaked into the pose (a 5 % scale gives 0.10);
* beyond ``NEAR_TOL``, or det <= 0: not a rotation, an error everywhere.

Matrices within :data:`EXACT_TOL` (1e-9) are kept bit for bit (hwangmod's own files never change).
"""

from __future__ import annotations

import numpy as np

STRICT_TOL = 1e-4  # hwangmod's rule (and jsonio's strict load)
NEAR_TOL = 0.05  # a near-rotation (other tools' rounded files) is projected onto SO(3)
EXACT_TOL = 1e-9  # below this a matrix is kept as it is


def deviation(R) -> float:
    """``max(max |R Rᵀ − I|, |det R − 1|)`` of a 3x3 matrix (inf for a non-finite one)."""
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return float("inf")
    return float(max(np.abs(R @ R.T - np.eye(3)).max(), abs(np.linalg.det(R) - 1.0)))


def nearest(R) -> np.ndarray:
    """The rotation closest to ``R`` (Frobenius norm): ``U Vᵀ`` of its SVD, det forced to +1."""
    U, _, Vt = np.linalg.svd(np.asarray(R, float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def is_near_rotation(R, tol: float = NEAR_TOL) -> bool:
    """Within ``tol`` of a rotation and with a positive determinant."""
    R = np.asarray(R, float)
    return deviation(R) <= tol and float(np.linalg.det(R)) > 0


def orthonormalise(R, tol: float = NEAR_TOL) -> tuple[np.ndarray, float] | None:
    """(the rotation to use, the deviation of ``R``): ``R`` itself within :data:`EXACT_TOL`, else its
    nearest rotation; None when ``R`` is not a near-rotation (beyond ``tol``, or det <= 0)."""
    R = np.asarray(R, float)
    dev = deviation(R)
    if dev <= EXACT_TOL:
        return R, dev
    if not is_near_rotation(R, tol):
        return None
    return nearest(R), dev
