"""Opening motions of the hand: carried with the part, or turning less than the hinge (float64 geometry)."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.actuation import hand_motion, joint_motion
from grasping.gripper import tcp_pose
from sim.geometry import axis_angle_to_matrix, rotation_angle_deg

AXIS = np.array([0.0, 1.0, 0.0])  # a bottom hinge along y, as the dishwasher's
ORIGIN = np.array([0.3, 0.0, 0.03])
T_GRASP = tcp_pose(np.array([0.1, 0.0, 0.33]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))


def test_follow_one_is_the_rigid_part_motion():
    for amount in (0.1, 0.5, 0.85):
        np.testing.assert_allclose(hand_motion("revolute", AXIS, ORIGIN, amount, T_GRASP, 1.0),
                                   joint_motion("revolute", AXIS, ORIGIN, amount) @ T_GRASP, atol=1e-12)


@pytest.mark.parametrize("follow", [0.0, 0.35, 0.6])
def test_partial_follow_keeps_the_tcp_on_the_arc_and_turns_by_the_fraction(follow):
    amount = 0.8
    T = hand_motion("revolute", AXIS, ORIGIN, amount, T_GRASP, follow)
    rigid = joint_motion("revolute", AXIS, ORIGIN, amount) @ T_GRASP
    # Same point on the handle's circle about the hinge ...
    np.testing.assert_allclose(T[:3, 3], rigid[:3, 3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm((T[:3, 3] - ORIGIN)[[0, 2]]),
                               np.linalg.norm((T_GRASP[:3, 3] - ORIGIN)[[0, 2]]), atol=1e-12)
    # ... turned by follow * amount about the hinge axis from the grasp.
    expected = axis_angle_to_matrix(AXIS, follow * amount) @ T_GRASP[:3, :3]
    assert rotation_angle_deg(T[:3, :3], expected) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_prismatic_motion_ignores_follow():
    T = hand_motion("prismatic", np.array([1.0, 0.0, 0.0]), ORIGIN, 0.1, T_GRASP, 0.3)
    np.testing.assert_allclose(T[:3, :3], T_GRASP[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], T_GRASP[:3, 3] + [0.1, 0.0, 0.0], atol=1e-12)
