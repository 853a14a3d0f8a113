"""sim.geometry: float64 round trips and agreement with PyBullet's conventions."""
import numpy as np
import pybullet
import pytest

from sim import geometry as g


def random_rotations(n, rng):
    q = rng.standard_normal((n, 4))
    return g.quat_to_matrix(q)


def test_quat_matrix_round_trip_float64():
    rng = np.random.default_rng(0)
    R = random_rotations(500, rng)
    np.testing.assert_allclose(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(g.quat_to_matrix(g.matrix_to_quat(R)), R, atol=1e-12)


def test_quat_matches_pybullet():
    rng = np.random.default_rng(1)
    for rpy in rng.uniform(-3, 3, (20, 3)):
        q = np.array(pybullet.getQuaternionFromEuler(rpy.tolist()))
        R_pb = np.array(pybullet.getMatrixFromQuaternion(q.tolist())).reshape(3, 3)
        np.testing.assert_allclose(g.quat_to_matrix(q), R_pb, atol=1e-9)
        np.testing.assert_allclose(g.euler_to_matrix(rpy), R_pb, atol=1e-9)


@pytest.mark.parametrize("pitch", [0.3, np.pi / 2 - 1e-4, np.pi / 2, -np.pi / 2, -np.pi / 2 + 1e-7])
def test_euler_round_trip_including_gimbal_lock(pitch):
    rng = np.random.default_rng(2)
    rpy = rng.uniform(-np.pi, np.pi, (100, 3))
    rpy[:, 1] = pitch
    R = g.euler_to_matrix(rpy)
    back = g.matrix_to_euler(R)
    np.testing.assert_allclose(g.euler_to_matrix(back), R, atol=1e-6)
    assert np.all(np.abs(back[:, 1]) <= np.pi / 2 + 1e-12)


def test_transform_inverse_and_points():
    rng = np.random.default_rng(3)
    T = g.make_transform(random_rotations(10, rng), rng.standard_normal((10, 3)))
    np.testing.assert_allclose(g.invert_transform(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    pts = rng.standard_normal((10, 7, 3))
    back = g.transform_points(g.invert_transform(T), g.transform_points(T, pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_joint_transform_revolute_fixes_axis_points_and_prismatic_translates():
    axis, origin = np.array([0.0, 0.0, 2.0]), np.array([0.1, 0.2, 0.0])
    T = g.joint_transform("revolute", axis, origin, np.pi / 2)
    on_axis = origin + np.array([0, 0, 0.5])
    np.testing.assert_allclose(g.transform_points(T, on_axis[None])[0], on_axis, atol=1e-12)
    p = origin + np.array([1.0, 0, 0])
    np.testing.assert_allclose(g.transform_points(T, p[None])[0], origin + np.array([0, 1.0, 0]), atol=1e-12)
    T = g.joint_transform("prismatic", np.array([1.0, 0, 0]), origin, 0.3)
    np.testing.assert_allclose(T[:3, 3], [0.3, 0, 0])
    with pytest.raises(ValueError, match="joint_type"):
        g.joint_transform("ball", axis, origin, 0.1)


def test_rotation_angle_and_look_at():
    R = g.axis_angle_to_matrix(np.array([1.0, 1.0, 0.0]), np.radians(30.0))
    assert g.rotation_angle_deg(np.eye(3), R) == pytest.approx(30.0)
    T = g.look_at(np.array([1.0, 0.0, 1.0]), np.zeros(3))
    z = T[:3, 2]
    np.testing.assert_allclose(z, -np.array([1.0, 0.0, 1.0]) / np.sqrt(2), atol=1e-12)
    assert T[2, 1] < 0  # image "down" (y) points towards the world floor
