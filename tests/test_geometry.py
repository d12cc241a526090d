"""Rotations, look-at, projection and the Blender <-> OpenCV camera conversion."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hwangmod.core import geometry as g

vec3 = st.lists(st.floats(-5, 5, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=60, deadline=None)
@given(vec3)
def test_axis_angle_and_quaternion_roundtrip(aa):
    aa = np.asarray(aa)
    if np.linalg.norm(aa) > np.pi - 1e-3:  # keep a unique axis-angle representation
        aa = aa / np.linalg.norm(aa) * (np.pi - 1e-3) * 0.99
    R = g.rotmat_from_axis_angle(aa)
    assert g.is_rotation(R)
    np.testing.assert_allclose(g.axis_angle_from_rotmat(R), aa, atol=1e-7)
    q = g.quat_from_rotmat(R)
    assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-9
    np.testing.assert_allclose(g.rotmat_from_quat(q), R, atol=1e-9)
    np.testing.assert_allclose(g.rotation_angle_deg(R), np.degrees(np.linalg.norm(aa)), atol=1e-4)


def test_rotation_about_z_by_hand():
    R = g.rot_about([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(g.quat_from_rotmat(R), [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12)


def test_is_rotation_rejects_reflection_and_scale():
    assert not g.is_rotation(np.diag([1, 1, -1.0]))
    assert not g.is_rotation(np.eye(3) * 1.01)
    assert not g.is_rotation(np.full((3, 3), np.nan))


def test_uniform_rotations_have_haar_statistics():
    Rs = g.random_rotation(np.random.default_rng(0), 20000)
    # Haar measure on SO(3): E[trace R] = 0 and the image of any axis is uniform on the sphere
    tr = np.trace(Rs, axis1=1, axis2=2)
    assert abs(tr.mean()) < 0.03  # E[1 + 2 cos(theta)] = 0 under the Haar measure
    z = Rs[:, :, 2]  # image of the z axis is uniform on the sphere
    assert np.abs(z.mean(axis=0)).max() < 0.02


def test_look_at_points_optical_axis_at_target_with_image_up():
    eye, target = np.array([1.0, -2.0, 0.5]), np.array([0.0, 0.0, 0.3])
    R, t = g.look_at(eye, target)
    assert g.is_rotation(R)
    pc = R @ target + t
    np.testing.assert_allclose(pc[:2], 0, atol=1e-12)
    assert pc[2] > 0
    up_in_cam = R @ np.array([0, 0, 1.0])
    assert up_in_cam[1] < 0  # world up is image up (-y)
    R2, t2 = g.look_at(eye, target, roll_rad=0.3)
    np.testing.assert_allclose(R2 @ target + t2, pc, atol=1e-12)  # roll keeps the target centred


def test_projection_known_points():
    K = g.intrinsics(615.0, 615.0, 319.5, 239.5)
    uv, z = g.project(K, np.eye(3), [0, 0, 500.0], np.array([[0, 0, 0], [100.0, -50.0, 0]]))
    np.testing.assert_allclose(uv, [[319.5, 239.5], [319.5 + 615 * 100 / 500, 239.5 - 615 * 50 / 500]])
    np.testing.assert_allclose(z, [500, 500])


@settings(max_examples=40, deadline=None)
@given(vec3, vec3)
def test_blender_opencv_roundtrip(aa, tvec):
    R = g.rotmat_from_axis_angle(aa)
    t = np.asarray(tvec)
    M = g.blender_matrix_world(R, t)
    R2, t2 = g.opencv_from_blender_matrix_world(M)
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, t, atol=1e-9)


def test_blender_camera_looks_down_minus_z():
    R, t = g.look_at([0, 0, 1.0], [0, 0, 0], up=(0, 1, 0))
    M = g.blender_matrix_world(R, t)
    np.testing.assert_allclose(M[:3, 3], [0, 0, 1])
    np.testing.assert_allclose(M[:3, :3] @ [0, 0, -1], [0, 0, -1], atol=1e-12)  # Blender view dir
    np.testing.assert_allclose(M[:3, :3] @ [0, 1, 0], [0, 1, 0], atol=1e-12)  # Blender up = world up


def test_blender_intrinsics_roundtrip_and_centre_convention():
    K = g.intrinsics(615.0, 615.0, 319.5, 239.5)
    p = g.blender_camera_params(K, 640, 480)
    assert p["shift_x"] == 0 and p["shift_y"] == 0 and abs(p["lens"] - 36 * 615 / 640) < 1e-12
    K2 = g.intrinsics(610.0, 610.0, 322.0, 236.0)
    np.testing.assert_allclose(g.K_from_blender_camera_params(g.blender_camera_params(K2, 640, 480), 640, 480), K2)
