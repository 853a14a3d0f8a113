"""The Panda wrapper: pybullet's link poses agree with the IK model's FK; the TCP convention."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.robot import MAX_WIDTH, TCP_OFFSET, PandaConfig
from sim.geometry import invert_transform
from tests.grasping.helpers import make_scene


def test_fk_agrees_with_pybullet_link_poses(ik):
    # An off-origin, turned base also checks that T_world_base is applied the same way.
    s = make_scene(PandaConfig(base_position=(0.1, -0.2, 0.3), base_yaw=0.7))
    robot = s.robot
    np.testing.assert_allclose(robot.link_pose(-1), robot.T_world_base, atol=1e-9)
    rng = np.random.default_rng(1)
    for q in ik.sample_configurations(rng, 20):
        robot.reset(q)
        T_pb = robot.T_world_tcp()
        T_pk = robot.T_world_base @ ik.fk(q)
        # Element-wise: pybullet's quaternions carry ~1e-7 rounding, which an arccos-based
        # angle would inflate to ~0.01 deg.
        np.testing.assert_allclose(T_pb, T_pk, atol=2e-6)
        np.testing.assert_allclose(robot.T_world_hand(), T_pk @ invert_transform(robot.T_hand_tcp), atol=2e-6)
        np.testing.assert_allclose(robot.joint_positions(), q, atol=1e-12)
    s.client.disconnect()


def test_tcp_sits_between_the_fingertips(scene):
    robot = scene.robot
    T_hand_tcp = invert_transform(robot.T_world_hand()) @ robot.T_world_tcp()
    np.testing.assert_allclose(T_hand_tcp[:3, 3], [0.0, 0.0, TCP_OFFSET], atol=1e-9)
    # Finger link origins sit on the hand's z axis +-width/2 along y; the TCP is on their midline.
    T_tcp_left = invert_transform(robot.T_world_tcp()) @ robot.link_pose(robot.finger_links[0])
    T_tcp_right = invert_transform(robot.T_world_tcp()) @ robot.link_pose(robot.finger_links[1])
    assert T_tcp_left[1, 3] == pytest.approx(MAX_WIDTH / 2, abs=1e-6)
    assert T_tcp_right[1, 3] == pytest.approx(-MAX_WIDTH / 2, abs=1e-6)
    assert robot.width() == pytest.approx(MAX_WIDTH, abs=1e-9)
