"""Poses from 2D–3D point pairs: solvePnP (SQPnP, or EPnP + RANSAC), then Levenberg–Marquardt refinement.

Input per fruit: >= 4 pairs (model point in mm, image pixel in the *undistorted* image). Degenerate input
is refused with a clear line: fewer than 4 pairs, (nearly) collinear model or image points, or a solution
that puts the fruit behind the camera. The report gives the per-point reprojection error (px).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hwangmod.core.errors import HwangmodError
from hwangmod.core.geometry import project_cam

COLLINEAR_TOL = 1e-3  # smallest/largest singular value of the centred points


@dataclass
class PnPResult:
    R: np.ndarray
    t: np.ndarray  # mm
    errors_px: np.ndarray
    inliers: np.ndarray

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.errors_px ** 2)))


def _collinear(pts: np.ndarray) -> bool:
    c = pts - pts.mean(0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[0] == 0 or (s[1] / s[0]) < COLLINEAR_TOL


def solve_pose(model_pts, image_pts, K, method: str = "sqpnp", where: str = "") -> PnPResult:
    P = np.asarray(model_pts, np.float64).reshape(-1, 3)
    p = np.asarray(image_pts, np.float64).reshape(-1, 2)
    w = f"{where}: " if where else ""
    if len(P) != len(p):
        raise HwangmodError(f"{w}{len(P)} model points but {len(p)} image points")
    if len(P) < 4:
        raise HwangmodError(f"{w}needs at least 4 point pairs, got {len(P)}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(p))):
        raise HwangmodError(f"{w}points contain NaN or infinity")
    if _collinear(P):
        raise HwangmodError(f"{w}model points are collinear: the pose is not determined")
    if _collinear(np.hstack([p, np.zeros((len(p), 1))])):
        raise HwangmodError(f"{w}image points are collinear: the pose is not determined")
    K = np.asarray(K, np.float64)
    dist = np.zeros(5)
    if method == "ransac":
        ok, rvec, tvec, inl = cv2.solvePnPRansac(P, p, K, dist, flags=cv2.SOLVEPNP_EPNP, reprojectionError=4.0,
                                                 iterationsCount=200)
        inl = np.zeros(0, int) if inl is None else inl.ravel()
    else:
        ok, rvec, tvec = cv2.solvePnP(P, p, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        inl = np.arange(len(P))
    if not ok or len(inl) < 4:
        raise HwangmodError(f"{w}solvePnP found no pose")
    rvec, tvec = cv2.solvePnPRefineLM(P[inl], p[inl], K, dist, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.ravel()
    Pc = P @ R.T + t
    if np.any(Pc[:, 2] <= 0):
        raise HwangmodError(f"{w}the solved pose puts points behind the camera (mirrored or inconsistent pairs?)")
    uv, _ = project_cam(K, Pc)
    err = np.linalg.norm(uv - p, axis=1)
    return PnPResult(R, t, err, inl)
