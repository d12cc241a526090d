"""``hwangmod calibrate``: intrinsics and distortion from checkerboard (or ChArUco) images.

Checkerboard: ``--board COLSxROWS`` counts *inner* corners, ``--square`` is the square side in mm.
Corners are found with ``findChessboardCornersSB`` (falling back to ``findChessboardCorners``) and refined
to sub-pixel accuracy (``cornerSubPix``); ``calibrateCamera`` gives K and the distortion (k1 k2 p1 p2 k3).
Every image is reported: used (with its RMS reprojection error) or rejected with the reason.
Output: BOP ``camera.json`` (fx fy cx cy width height depth_scale — BOP has no distortion: real images are
undistorted when they are added, see label.py) and ``camera_calibration.json`` beside it (K, dist, RMS,
per-image errors).
"""

from __future__ import annotations

import glob as globmod
import json
import re
from pathlib import Path

import cv2
import numpy as np

from hwangmod.bop import jsonio
from hwangmod.bop.images import read_image
from hwangmod.bop.layout import CAMERA_CALIBRATION
from hwangmod.core.atomic import write_text_atomic
from hwangmod.core.errors import FormatError, HwangmodError


def parse_board(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2:
        raise HwangmodError(f"--board must be COLSxROWS inner corners, each >= 2 (e.g. 9x6), got {text!r}")
    return int(m.group(1)), int(m.group(2))


def board_points(cols: int, rows: int, square_mm: float) -> np.ndarray:
    """Inner-corner coordinates on the board plane (z = 0), mm, row by row."""
    g = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32)
    return np.hstack([g * square_mm, np.zeros((len(g), 1), np.float32)])


def find_corners(gray: np.ndarray, cols: int, rows: int):
    ok, c = cv2.findChessboardCornersSB(gray, (cols, rows), flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        ok, c = cv2.findChessboardCorners(gray, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, c.astype(np.float32), (5, 5), (-1, -1), crit)


_MAGIC = re.compile(r"[*?[]")


def expand_patterns(names) -> list[Path]:
    """The image paths: a name that is no file but a glob pattern (``shots/*.png`` quoted, or from a shell
    that does not expand) stands for the files it matches, sorted; one that matches nothing stays as given."""
    out = []
    for n in names:
        hits = sorted(globmod.glob(str(n))) if not Path(n).exists() and _MAGIC.search(str(n)) else []
        out += [Path(h) for h in hits] or [Path(n)]
    return out


def _gray(p: Path, rejected: list) -> np.ndarray | None:
    """The image as greyscale, or None with the reason appended to ``rejected``."""
    try:
        return read_image(p, cv2.IMREAD_GRAYSCALE)
    except FormatError as exc:
        why = exc.message
        if why == "file not found" and _MAGIC.search(str(p)):
            why = "no file matches this pattern"
        rejected.append({"image": str(p), "reason": why})
        return None


def calibrate(images, board: str, square_mm: float, charuco: bool = False) -> dict:
    if square_mm <= 0:
        raise HwangmodError(f"--square must be positive, got {square_mm}")
    cols, rows = parse_board(board)
    if charuco:
        return _calibrate_charuco(images, cols, rows, square_mm)
    obj = board_points(cols, rows, square_mm)
    obj_pts, img_pts, used, rejected, size = [], [], [], [], None
    for p in expand_patterns(images):
        im = _gray(p, rejected)
        if im is None:
            continue
        if size is None:
            size = im.shape[::-1]
        elif im.shape[::-1] != size:
            rejected.append({"image": str(p), "reason": f"size {im.shape[1]}x{im.shape[0]} differs from {size[0]}x{size[1]}"})
            continue
        c = find_corners(im, cols, rows)
        if c is None:
            rejected.append({"image": str(p), "reason": f"no {cols}x{rows} checkerboard found"})
            continue
        obj_pts.append(obj)
        img_pts.append(c)
        used.append(str(p))
    return _solve(obj_pts, img_pts, used, rejected, size)


def _solve(obj_pts, img_pts, used, rejected, size) -> dict:
    if len(used) < 3:
        raise HwangmodError(f"need at least 3 usable board images, found {len(used)}"
                            + (f" (rejected: {'; '.join(r['image'] + ': ' + r['reason'] for r in rejected[:3])})" if rejected else ""))
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    per = []
    for o, i, r, t, name in zip(obj_pts, img_pts, rvecs, tvecs, used):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        per.append({"image": name, "rms_px": float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, 1))))})
    return {"width": int(size[0]), "height": int(size[1]), "K": K, "dist": dist.ravel(), "rms_px": float(rms),
            "images": per, "rejected": rejected}


def _calibrate_charuco(images, cols, rows, square_mm):
    """ChArUco board of cols x rows *squares* (DICT_5X5_100, markers 0.75 of the square)."""
    aruco = cv2.aruco
    dictionary = aruco.getPredefinedDictionary(aruco.DICT_5X5_100)
    board = aruco.CharucoBoard((cols, rows), square_mm, 0.75 * square_mm, dictionary)
    det = aruco.CharucoDetector(board)
    obj_pts, img_pts, used, rejected, size = [], [], [], [], None
    for p in expand_patterns(images):
        im = _gray(p, rejected)
        if im is None:
            continue
        size = size or im.shape[::-1]
        corners, ids, _, _ = det.detectBoard(im)
        if ids is None or len(ids) < 6:
            rejected.append({"image": str(p), "reason": "fewer than 6 ChArUco corners found"})
            continue
        o, i = board.matchImagePoints(corners, ids)
        obj_pts.append(o.astype(np.float32))
        img_pts.append(i.astype(np.float32))
        used.append(str(p))
    return _solve(obj_pts, img_pts, used, rejected, size)


RMS_WARN_PX = 1.0  # a checkerboard found to sub-pixel accuracy fits far better than this
K3_WARN = 10.0  # |k3| beyond this is the fit bending the image corners, not a lens


def quality_warning(res: dict) -> str | None:
    """One line when the calibration looks poor (RMS above 1 px, an implausible k3), else None."""
    why = []
    if res["rms_px"] > RMS_WARN_PX:
        why.append(f"RMS {res['rms_px']:.2f} px > {RMS_WARN_PX:g} px")
    dist = np.asarray(res["dist"], float).ravel()
    if dist.size >= 5 and abs(dist[4]) > K3_WARN:
        why.append(f"k3 = {dist[4]:.4g} is implausible (|k3| > {K3_WARN:g})")
    if not why:
        return None
    return (f"poor calibration: {'; '.join(why)}; check --board (inner corners) and --square, and take more "
            "images with the board tilted and reaching the image corners")


def write_calibration(res: dict, out, depth_scale: float = 1.0) -> list[Path]:
    out = Path(out)
    jsonio.save_camera(out, res["width"], res["height"], res["K"], depth_scale)
    side = out.with_name(CAMERA_CALIBRATION)
    write_text_atomic(side, json.dumps({"K": np.asarray(res["K"]).tolist(), "dist": np.asarray(res["dist"]).tolist(),
                                "width": res["width"], "height": res["height"], "rms_px": res["rms_px"],
                                "images": res["images"], "rejected": res["rejected"]}, indent=1))
    return [out, side]


def load_calibration(camera_json, calibration=None) -> tuple[np.ndarray, np.ndarray, int, int]:
    """(K, dist, width, height) from camera.json and the distortion of ``calibration`` (default: the
    camera_calibration.json beside camera.json when present; none: no distortion)."""
    cam = jsonio.load_camera(camera_json)
    side = Path(calibration) if calibration else Path(camera_json).with_name(CAMERA_CALIBRATION)
    dist = np.zeros(5)
    if calibration or side.exists():
        d = jsonio.load_json(side)
        try:
            dist = np.asarray(d["dist"], float).ravel()
        except (KeyError, TypeError, ValueError):
            raise FormatError("expected a 'dist' list of distortion coefficients", side) from None
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise FormatError(f"'dist' needs 4, 5, 8, 12 or 14 finite coefficients, got {dist.size}", side)
    return cam["K"], dist, cam["width"], cam["height"]
