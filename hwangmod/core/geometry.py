"""Rotations, look-at, projection and the Blender <-> OpenCV camera conversion.

Conventions (DESIGN.md):
* Camera frame: OpenCV (x right, y down, z forward). Blender cameras look down -Z with +Y up.
* ``R_w2c, t_w2c`` map world points into the camera frame: ``X_c = R_w2c @ X_w + t_w2c``.
* Pixel centres follow OpenCV: pixel (i, j) is centred at u = i, v = j.
* Quaternions are (w, x, y, z).
* BOP files are in millimetres, Blender scenes in metres: :data:`M_PER_MM` is the one conversion factor.
"""

from __future__ import annotations

import numpy as np

from hwangmod.core import exact


def _rotation():
    """scipy's Rotation, imported on first use: importing hwangmod (and ``hwangmod --help``) stays fast."""
    from scipy.spatial.transform import Rotation

    return Rotation


M_PER_MM = 1e-3  # the only mm <-> m factor in hwangmod
MM_PER_M = 1e3

# Blender camera axes expressed in OpenCV camera axes (and vice versa): flip y and z.
CV_FROM_BLENDER_CAM = np.diag([1.0, -1.0, -1.0])


def rotmat_from_axis_angle(aa) -> np.ndarray:
    """Axis-angle vector (radians x unit axis) -> 3x3 rotation matrix (Rodrigues, in :mod:`hwangmod.core.exact`'s
    machine-independent arithmetic)."""
    aa = np.asarray(aa, float)
    angle = exact.norm(aa)
    if angle == 0.0:
        return np.eye(3)
    k = aa / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + exact.sin(angle) * K + (1.0 - exact.cos(angle)) * exact.mm(K, K)


def rotmat_from_unit_quat_xyzw(q) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), normalised here, -> (..., 3, 3) rotation matrices (exact arithmetic)."""
    q = np.asarray(q, float)
    x, y, z, w = np.moveaxis(q / exact.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def axis_angle_from_rotmat(R) -> np.ndarray:
    return _rotation().from_matrix(np.asarray(R, float)).as_rotvec()


def quat_from_rotmat(R) -> np.ndarray:
    """3x3 rotation -> unit quaternion (w, x, y, z) with w >= 0."""
    x, y, z, w = _rotation().from_matrix(np.asarray(R, float)).as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def rotmat_from_quat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float)
    return _rotation().from_quat([x, y, z, w]).as_matrix()


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniform random rotation(s) on SO(3) (Haar measure): a normalised Gaussian quaternion, drawn as scipy's
    ``Rotation.random`` draws it (the same generator calls), converted in machine-independent arithmetic."""
    return rotmat_from_unit_quat_xyzw(rng.normal(size=4 if n is None else (n, 4)))


def rotation_angle_deg(R) -> float:
    """Angle of a rotation matrix in degrees (0..180)."""
    c = (np.trace(np.asarray(R, float)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def is_rotation(R, tol: float = 1e-5) -> bool:
    """True for a proper rotation: orthonormal (R R^T = I) with det +1, no scale."""
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.abs(R @ R.T - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1.0) < tol)


def rot_about(axis, angle_rad: float) -> np.ndarray:
    axis = np.asarray(axis, float)
    return rotmat_from_axis_angle(axis / exact.norm(axis) * angle_rad)


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll_rad: float = 0.0):
    """OpenCV camera at ``eye`` looking at ``target``; returns (R_w2c, t_w2c).

    Image "up" (-y) points as close to world ``up`` as possible, then the camera is rolled about
    its optical axis by ``roll_rad``.
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= exact.norm(z)
    up = np.asarray(up, float)
    x = exact.cross(z, up)  # camera x = forward x up  (right-handed, y down)
    if exact.norm(x) < 1e-9:
        x = exact.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= exact.norm(x)
    y = exact.cross(z, x)
    R_c2w = np.stack([x, y, z], axis=1)
    if roll_rad:
        R_c2w = exact.mm(R_c2w, rot_about([0, 0, 1], roll_rad))
    R_w2c = R_c2w.T.copy()
    return R_w2c, -exact.mm(R_w2c, eye)


def camera_centre(view: dict) -> np.ndarray:
    """The camera centre in world coordinates of a view ``{"R_w2c", "t_w2c"}``: ``-R_w2c^T t_w2c``."""
    return -exact.mm(np.asarray(view["R_w2c"], float).T, np.asarray(view["t_w2c"], float))


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def scale_intrinsics(K, sx: float, sy: float) -> np.ndarray:
    """Intrinsics after resizing an image by (sx, sy), OpenCV pixel centres kept: u' = sx (u + 0.5) - 0.5."""
    K = np.asarray(K, float).copy()
    K[0, 0] *= sx
    K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
    K[1, 1] *= sy
    K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
    return K


def transform(R, t, pts) -> np.ndarray:
    """Apply X' = R X + t to an (N, 3) array."""
    return exact.mm(np.asarray(pts, float), np.asarray(R, float).T) + np.asarray(t, float).reshape(1, 3)


def model_to_camera(R_w2c, t_w2c, R_m2w, t_m2w):
    """Compose a model->world pose with world->camera extrinsics -> (R_m2c, t_m2c) (same length unit)."""
    R_w2c = np.asarray(R_w2c, float)
    return exact.mm(R_w2c, R_m2w), exact.mm(R_w2c, t_m2w) + np.asarray(t_w2c, float)


def project_cam(K, pts_cam):
    """Project camera-frame points (N,3) (OpenCV frame) with intrinsics K -> (uv (N,2), z (N,)).

    Pixel (i, j) is centred at (u, v) = (i, j). Points with z <= 0 give inf/nan uv (callers drop them).
    The arithmetic (``fx*x/z + s*y/z + cx``) is the rasteriser's, so a box from these uv and a
    rasterised silhouette agree to the last bit.
    """
    K = np.asarray(K, float)
    p = np.asarray(pts_cam, float)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p[:, 0] / z + K[0, 1] * p[:, 1] / z + K[0, 2]
        v = K[1, 1] * p[:, 1] / z + K[1, 2]
    return np.stack([u, v], axis=1), z


def project(K, R, t, pts):
    """Project model points (N,3) with pose (R, t) and intrinsics K. Returns (uv (N,2), z (N,))."""
    return project_cam(K, transform(R, t, pts))


def blender_matrix_world(R_w2c, t_w2c) -> np.ndarray:
    """OpenCV extrinsics -> Blender camera ``matrix_world`` (4x4, camera-to-world, same length unit)."""
    R_c2w = np.asarray(R_w2c, float).T
    M = np.eye(4)
    M[:3, :3] = exact.mm(R_c2w, CV_FROM_BLENDER_CAM)
    M[:3, 3] = -exact.mm(R_c2w, np.asarray(t_w2c, float).reshape(3))
    return M


def opencv_from_blender_matrix_world(M):
    """Blender camera ``matrix_world`` (4x4) -> OpenCV (R_w2c, t_w2c)."""
    M = np.asarray(M, float)
    R_c2w = exact.mm(M[:3, :3], CV_FROM_BLENDER_CAM)
    R_w2c = R_c2w.T
    return R_w2c, -exact.mm(R_w2c, M[:3, 3])


def blender_camera_params(K, width: int, height: int, sensor_width_mm: float = 36.0) -> dict:
    """Blender camera settings reproducing K with OpenCV pixel centres (sensor_fit HORIZONTAL).

    A centred principal point is cx = (W-1)/2, cy = (H-1)/2 (checked against Cycles, DESIGN.md).
    Shifts are in units of the larger image dimension. fx != fy is expressed as pixel aspect.
    """
    K = np.asarray(K, float)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    size = float(max(width, height))
    return {
        "sensor_fit": "HORIZONTAL",
        "sensor_width": sensor_width_mm,
        "lens": sensor_width_mm * fx / width,
        "shift_x": ((width - 1) / 2.0 - cx) / size,
        "shift_y": (cy - (height - 1) / 2.0) / size,
        "pixel_aspect_x": 1.0,
        "pixel_aspect_y": fx / fy,
    }


def K_from_blender_camera_params(p: dict, width: int, height: int) -> np.ndarray:
    """Inverse of :func:`blender_camera_params`."""
    fx = p["lens"] * width / p["sensor_width"]
    fy = fx / p.get("pixel_aspect_y", 1.0)
    size = float(max(width, height))
    cx = (width - 1) / 2.0 - p["shift_x"] * size
    cy = (height - 1) / 2.0 + p["shift_y"] * size
    return intrinsics(fx, fy, cx, cy)
