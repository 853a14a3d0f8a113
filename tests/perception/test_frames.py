import numpy as np
import pytest

from perception.frames import gravity_rotation, work_rotation
from sim.geometry import look_at


@pytest.mark.parametrize("eye", [(0.5, 0.2, 0.4), (-0.3, 0.6, 0.2), (0.01, 0.0, 0.8)])
def test_gravity_frame_axes(eye):
    T_wc = look_at(np.array(eye), np.zeros(3))
    R = gravity_rotation(T_wc)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1) < 1e-12
    # z of the gravity frame is world up
    up_cam = T_wc[:3, :3].T @ np.array([0.0, 0, 1])
    np.testing.assert_allclose(R[2], up_cam, atol=1e-12)
    # x is the camera heading: horizontal and in the plane of the optical axis
    assert abs(R[0] @ up_cam) < 1e-12 and R[0] @ np.array([0, 0, 1.0]) > 0


def test_straight_down_camera_falls_back():
    T_wc = look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    R = gravity_rotation(T_wc)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_camera_frame_is_identity_and_gravity_needs_extrinsics():
    np.testing.assert_array_equal(work_rotation("camera", None), np.eye(3))
    with pytest.raises(ValueError, match="T_world_cam"):
        work_rotation("gravity", None)
    with pytest.raises(ValueError, match="frame"):
        work_rotation("world", None)
