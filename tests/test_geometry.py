"""Geometry round trips and pose interpolation against analytic trajectories."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ctem.errors import CtemError
from ctem.geometry import PinholeCamera, PoseTrajectory, apply, camera_poses, from_quat_trans, invert, make
from ctem.geometry.rotation import angle_between, continuous
from ctem.geometry.se3 import relative, to_quat_trans

RNG = np.random.default_rng(0)


def random_T(n=None):
    R = Rotation.random(n, random_state=1).as_matrix()
    t = RNG.normal(size=(3,) if n is None else (n, 3))
    return make(R, t)


def test_project_of_backproject_is_identity():
    cam = PinholeCamera(np.array([[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]]), 640, 480)
    uv = np.stack([RNG.uniform(-0.5, 639.5, 1000), RNG.uniform(-0.5, 479.5, 1000)], -1)
    z = RNG.uniform(0.2, 10, 1000)
    uv2, z2 = cam.project(cam.backproject(uv, z))
    np.testing.assert_allclose(uv2, uv, atol=1e-9)
    np.testing.assert_allclose(z2, z, atol=1e-12)


def test_pixel_centre_convention_principal_point():
    cam = PinholeCamera.from_fov(8, 6, 90.0)
    # the optical axis passes through the centre of the image: between pixels 3 and 4, rows 2 and 3
    assert cam.cx == 3.5 and cam.cy == 2.5
    grid = cam.pixel_grid()
    assert tuple(grid[0, 0]) == (0.0, 0.0) and tuple(grid[5, 7]) == (7.0, 5.0)
    assert cam.in_image(np.array([[-0.5, -0.5], [7.49, 5.49]])).all()
    assert not cam.in_image(np.array([[7.5, 0.0], [0.0, -0.51]])).any()


def test_scaled_camera_keeps_the_same_rays():
    cam = PinholeCamera(np.array([[690.0, 0, 479.5], [0, 690.0, 269.5], [0, 0, 1]]), 960, 540)
    half = cam.scaled(480, 270)
    # the top-left corner of the image is the same ray at both resolutions
    corner_full = cam.backproject(np.array([-0.5, -0.5]), 1.0)
    corner_half = half.backproject(np.array([-0.5, -0.5]), 1.0)
    np.testing.assert_allclose(corner_full, corner_half, atol=1e-12)


def test_backproject_depth_shape_checked():
    cam = PinholeCamera.from_fov(8, 6, 60)
    with pytest.raises(CtemError, match="does not match"):
        cam.backproject_depth(np.ones((5, 8)))


def test_se3_inverse_and_compose():
    T = random_T(50)
    I = T @ invert(T)
    np.testing.assert_allclose(I, np.broadcast_to(np.eye(4), I.shape), atol=1e-12)
    p = RNG.normal(size=(20, 3))
    A, B = random_T(), random_T()
    np.testing.assert_allclose(apply(A @ B, p), apply(A, apply(B, p)), atol=1e-12)
    np.testing.assert_allclose(apply(relative(A, B), p), apply(invert(B), apply(A, p)), atol=1e-12)


def test_quat_round_trip_xyzw_order():
    T = random_T(30)
    q7 = to_quat_trans(T)
    np.testing.assert_allclose(np.linalg.norm(q7[:, 3:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(from_quat_trans(q7), T, atol=1e-12)
    # (x, y, z, w): a 90 deg rotation about z is (0, 0, sin 45, cos 45)
    Rz = make(Rotation.from_euler("z", 90, degrees=True).as_matrix(), np.zeros(3))
    np.testing.assert_allclose(to_quat_trans(Rz)[3:], [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)


def test_continuous_quaternions():
    q = Rotation.from_euler("z", np.linspace(0, 3, 50)[:, None]).as_quat()
    q[1::2] *= -1
    c = continuous(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=1) > 0)
    np.testing.assert_allclose(angle_between(c, q), 0, atol=1e-7)


def _traj():
    t = np.linspace(0, 10, 11)
    yaw = 0.3 * t  # constant yaw rate 0.3 rad/s
    q = Rotation.from_euler("z", yaw[:, None]).as_quat()
    q[::3] *= -1  # sign flips must not matter
    pos = np.stack([0.1 * t, -0.2 * t, np.full_like(t, 1.0)], -1)
    return PoseTrajectory(t, np.concatenate([pos, q], 1), max_gap=1.5)


def test_slerp_at_ends_and_halfway():
    traj = _traj()
    T0, T1, Th = traj.interpolate(np.array([2.0, 3.0, 2.5]))
    np.testing.assert_allclose(T0[:3, :3], Rotation.from_euler("z", 0.6).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(T1[:3, :3], Rotation.from_euler("z", 0.9).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(Th[:3, :3], Rotation.from_euler("z", 0.75).as_matrix(), atol=1e-12)


def test_interpolation_matches_analytic_trajectory():
    traj = _traj()
    t = RNG.uniform(0, 10, 200)
    T = traj.interpolate(t)
    np.testing.assert_allclose(T[:, :3, 3], np.stack([0.1 * t, -0.2 * t, np.ones_like(t)], -1), atol=1e-12)
    np.testing.assert_allclose(T[:, :3, :3], Rotation.from_euler("z", 0.3 * t[:, None]).as_matrix(), atol=1e-10)


def test_outside_coverage_and_gap_errors_name_the_stamp():
    traj = _traj()
    with pytest.raises(CtemError, match=r"10\.500000 s is outside the pose coverage"):
        traj.interpolate(10.5)
    t = np.array([0.0, 1.0, 5.0, 6.0])
    gappy = PoseTrajectory(t, np.tile([0, 0, 0, 0, 0, 0, 1.0], (4, 1)), max_gap=1.5)
    with pytest.raises(CtemError, match=r"stamp 3\.000000 s falls in a pose gap of 4\.000 s"):
        gappy.interpolate(3.0)
    gappy.interpolate(5.0)  # a stamp exactly on a sample is fine


def test_camera_chain_with_clock_offset():
    traj = _traj()
    T_bc = make(Rotation.from_euler("x", -100, degrees=True).as_matrix(), np.array([0.2, 0, 1.1]))
    got = camera_poses(traj, np.array([4.0]), T_bc, clock_offset=0.5)[0]
    np.testing.assert_allclose(got, traj.interpolate(4.5) @ T_bc, atol=1e-12)
