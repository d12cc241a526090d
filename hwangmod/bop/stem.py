"""The stem (peduncle) of a fruit instance: its axis and its point, derived from the pose and the model.

Fruit models are symmetric about their stem axis, model +Z pointing from the fruit to the peduncle
(DESIGN.md; hwangmod/mesh puts a scan's stem scar at +Z). So, per GT instance (R = cam_R_m2c, t = cam_t_m2c
in mm, OpenCV camera frame), with no file of its own (the dataset bytes stay as they are):

* stem axis  a = R·ẑ, the third column of R: a unit vector in the camera frame;
* stem point p = R·p_m + t (mm, camera frame), p_m = (0, 0, min_z + size_z) from models/models_info: the top of
  the model along its stem axis (for the procedural citrus the stem scar's rim; the scar is 1.5 mm deeper);
* stem pixel  (u, v) = π(K p) in OpenCV pixel centres (NaN when the point is not in front of the camera).

The same functions give a pose estimate's stem axis, so ground truth and prediction can never disagree
on the convention. Angles between axes: :func:`axis_angle_deg` (sign-invariant on request, for models
whose stem end cannot be told from the other; citrus can: the calyx marks it). Units mm, px, degrees.
"""

from __future__ import annotations

import numpy as np

from hwangmod.bop import jsonio, layout
from hwangmod.core.geometry import project_cam

STEM_AXIS_MODEL = np.array([0.0, 0.0, 1.0])  # model frame: +Z points to the peduncle


def model_stem_point(info: dict) -> np.ndarray:
    """(3,) mm in the model frame: the top of the model along +Z, from one models_info record."""
    return np.array([0.0, 0.0, float(info["min_z"]) + float(info["size_z"])])


def model_stem_points(models_info: dict) -> dict[int, np.ndarray]:
    """{obj_id: model_stem_point} of a whole models_info mapping (records without a box are left out)."""
    return {int(o): model_stem_point(r) for o, r in models_info.items() if "min_z" in r and "size_z" in r}


def dataset_stem_points(root) -> dict[int, np.ndarray]:
    """{obj_id: model_stem_point} of a dataset, from models/models_info.json (the models it was rendered
    with; models_eval/ is a simplified copy whose box differs by a fraction of a mm); {} when absent."""
    p = layout.DatasetLayout(root).models_info()
    return model_stem_points(jsonio.load_models_info(p)) if p.exists() else {}


def stem_axis(R) -> np.ndarray:
    """R (..., 3, 3) model -> camera -> the stem axis (..., 3) in the camera frame (unit: R is a rotation)."""
    return np.asarray(R, float)[..., :, 2]


def stem_point(R, t, p_model) -> np.ndarray:
    """R (..., 3, 3), t (..., 3) mm, p_model (3,) or (..., 3) mm -> the stem point (..., 3) mm, camera frame."""
    R, t, p = np.asarray(R, float), np.asarray(t, float), np.asarray(p_model, float)
    return np.einsum("...ij,...j->...i", R, np.broadcast_to(p, t.shape)) + t


def stem_pixel(K, point) -> np.ndarray:
    """K (3, 3), point (N, 3) mm camera frame -> (N, 2) px (NaN where the point is not in front of the camera)."""
    pts = np.asarray(point, float).reshape(-1, 3)
    uv = np.full((len(pts), 2), np.nan)
    front = pts[:, 2] > 0
    if front.any():
        uv[front] = project_cam(np.asarray(K, float), pts[front])[0]
    return uv


def axis_angle_deg(a, b, sign_invariant: bool = False) -> np.ndarray:
    """Angle (deg, in [0, 180], or [0, 90] when ``sign_invariant``) between axes a and b (..., 3)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    if sign_invariant:
        c = np.abs(c)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
