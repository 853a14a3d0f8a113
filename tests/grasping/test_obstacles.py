"""Observed obstacles: the points a frame gives of everything but the target, the robot and the
table, and the planner's checks of the hand and the arm against them (no simulator)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grasping.estimators import ObjectEstimate
from grasping.feasibility import ArmModel, Clutter, arm_hits, check_reach, clutter_hits, reachable_grasps, \
    segment_distances
from grasping.gripper import FINGER_THICKNESS, HAND_FRONT, finger_collisions, hand_hits, tcp_pose
from grasping.obstacles import ObstacleConfig, obstacle_points, thin_points
from grasping.plan_types import Candidate, GraspPlan, PlanFailure, PlannerConfig
from grasping.planner import GraspPlanner
from grasping.robot import HOME_Q
from grasping.types import Reason
from sim.geometry import make_transform
from tests.grasping.test_feasibility import Points

CONFIG = PlannerConfig()
DOWN = np.array([0.0, 0.0, -1.0])
Y = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def arm(ik) -> ArmModel:
    return ArmModel(ik, rng=np.random.default_rng(0))


# The hand and the arm against points ------------------------------------------------------------


def test_hand_hits_counts_fingers_and_hand_and_the_closing_region_on_request():
    T = tcp_pose(np.zeros(3), DOWN, Y)  # approach down, fingers closing along world y
    width = 0.06
    between = [0.0, 0.0, 0.0]  # at the TCP, between the pads
    finger = [0.0, width / 2 + FINGER_THICKNESS / 2, 0.0]
    hand = [0.0, 0.0, HAND_FRONT + 0.02]  # behind the TCP (up): inside the hand
    near = [0.0, width / 2 + FINGER_THICKNESS + 0.003, 0.0]  # 3 mm outside a finger
    above = [0.0, 0.0, HAND_FRONT + 0.09 + 0.05]  # 5 cm beyond the hand's back
    points = np.array([between, finger, hand, near, above])
    assert hand_hits(T, width, points) == 2
    assert hand_hits(T, width, points, between=True) == 3
    assert hand_hits(T, width, points, margin=0.005) == 3
    assert hand_hits(T, width, points, sweep=0.06) == 3  # the corridor reaches the point above
    assert finger_collisions(T, width, points, 0.0) == 2
    # Batched poses: (2, 3) of them, the second set 1 m away hits nothing.
    far = T.copy()
    far[0, 3] = 1.0
    batch = np.stack([np.stack([T, far, T]), np.stack([far, far, T])])
    np.testing.assert_array_equal(hand_hits(batch, width, points), [[2, 0, 2], [0, 0, 2]])
    assert hand_hits(batch, width, np.zeros((0, 3))).shape == (2, 3)


def test_segment_distances_in_float64():
    a = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    b = np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])  # the second segment is a point
    points = np.array([[0.5, 2.0, 0.0], [-3.0, 0.0, 4.0], [1.0, 1.0, 3.0]])
    d = segment_distances(a, b, points)
    assert d.dtype == np.float64 and d.shape == (2, 3)
    np.testing.assert_allclose(d[0], [2.0, 5.0, np.sqrt(1.0 + 9.0)], rtol=0, atol=1e-15)
    np.testing.assert_allclose(d[1], np.linalg.norm(points - 1.0, axis=1), rtol=0, atol=1e-15)


def test_arm_hits_see_points_on_the_arm_and_not_away_from_it(arm):
    line = arm.link_positions(HOME_Q, ("panda_link4", "panda_link5"))
    mid = (line[0][0] + line[1][0]) / 2  # the forearm's middle, base frame = world frame here
    points = np.array([mid, mid + [0.0, 0.0, 0.03], mid + [0.0, 0.0, 0.5]])
    np.testing.assert_array_equal(arm_hits(arm, np.stack([HOME_Q, HOME_Q]), points, CONFIG.arm_radius), [2, 2])


# Obstacle points from a frame -------------------------------------------------------------------


def frame():
    """A camera 1 m above the table looking straight down; a 10 cm tall block (a neighbour), the
    target (another block, its mask eroded by 2 px) and a robot link (at 0.5 m) in view."""
    K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
    T_world_cam = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.0]))
    depth = np.full((480, 640), 1.0, dtype=np.float32)
    depth[100:150, 100:150] = 0.9  # the neighbour
    depth[300:350, 300:350] = 0.9  # the target
    depth[0:40, 500:640] = 0.5  # the robot
    target = np.zeros(depth.shape, bool)
    target[302:348, 302:348] = True
    robot = np.zeros(depth.shape, bool)
    robot[0:40, 500:640] = True
    return depth, K, T_world_cam, target, robot


def test_obstacle_points_are_the_neighbour_only():
    depth, K, T_world_cam, target, robot = frame()
    points = obstacle_points(depth, K, T_world_cam, target, robot)
    assert points.shape[1] == 3 and len(points) > 50
    np.testing.assert_allclose(points[:, 2], 0.1, atol=1e-6)  # not the table, the robot or the target
    # All over the neighbour's footprint (pixels 100..149 -> x, y of the lifted points).
    lo, hi = (100 - 319.5) * 0.9 / 600, (149 - 319.5) * 0.9 / 600
    assert points[:, 0].min() >= lo - 1e-9 and points[:, 0].max() <= hi + 1e-9
    assert np.ptp(points[:, 0]) > 0.06 and np.ptp(points[:, 1]) > 0.06
    # One point per voxel.
    keys = np.floor(points / ObstacleConfig().voxel)
    assert len(np.unique(keys, axis=0)) == len(points)
    # Without the self-filter the robot's link shows; without the margin, the target's lost ring.
    with_robot = obstacle_points(depth, K, T_world_cam, target, None)
    assert np.any(np.isclose(with_robot[:, 2], 0.5))
    ring = obstacle_points(depth, K, T_world_cam, target, robot, ObstacleConfig(mask_margin_px=0))
    assert len(ring) > len(points)
    assert len(obstacle_points(depth, K, T_world_cam, target, robot, ObstacleConfig(enabled=False))) == 0


def test_thin_points_keeps_the_first_point_of_each_voxel_in_order():
    points = np.array([[0.001, 0.0, 0.0], [0.002, 0.0, 0.0], [0.05, 0.0, 0.0], [-0.02, 0.0, 0.0]])
    np.testing.assert_array_equal(thin_points(points, 0.01), points[[0, 2, 3]])
    assert thin_points(np.zeros((0, 3)), 0.01).shape == (0, 3)


def test_a_bad_obstacle_config_is_one_clear_error():
    with pytest.raises(ValueError, match="ObstacleConfig: .*voxel > 0"):
        ObstacleConfig(voxel=0.0)


# Motions against obstacles ------------------------------------------------------------------------


def wall(x: float) -> np.ndarray:
    """A 1 m tall, 1.2 m wide wall of points across the arm's way, at world x."""
    y, z = np.meshgrid(np.linspace(-0.6, 0.6, 61), np.linspace(0.0, 1.0, 51))
    return np.stack([np.full(y.size, x), y.ravel(), z.ravel()], axis=1)


@pytest.mark.parametrize("which", ["others", "target"])
def test_a_free_motion_through_a_wall_is_rejected_and_one_beyond_the_object_is_not(arm, which):
    c = Candidate(tcp_pose(np.array([0.5, 0.0, 0.1]), DOWN, Y), 0.05, 1.0, "top")
    (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], CONFIG)
    failure = check_reach(arm, c, q_grasp, CONFIG, False, Clutter(**{which: wall(0.4)}))
    assert isinstance(failure, PlanFailure) and failure.reason is Reason.COLLISION
    assert "top: the free motion to it would hit an observed object" in failure.detail
    reach = check_reach(arm, c, q_grasp, CONFIG, False, Clutter(**{which: wall(0.75)}))
    assert not isinstance(reach, PlanFailure), reach.detail


def test_the_target_may_be_approached_but_not_swept_by_the_free_motion(arm):
    c = Candidate(tcp_pose(np.array([0.5, 0.0, 0.1]), DOWN, Y), 0.05, 1.0, "top")
    (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], CONFIG)
    reach = check_reach(arm, c, q_grasp, CONFIG, False)
    path, _ = arm.plan_linear(c.T_world_tcp, reach.q_first)
    cloud = np.array([[0.5, 0.0, 0.1], [0.5, 0.0, 0.12]])  # where the pads close, on the approach
    assert clutter_hits(arm, path, c.width, Clutter(target=cloud), CONFIG, free=False) == 0
    assert clutter_hits(arm, path, c.width, Clutter(others=cloud), CONFIG, free=False) == 2


def box_estimate() -> ObjectEstimate:
    return ObjectEstimate(T_world_part=make_transform(np.eye(3), np.array([0.5, 0.0, 0.07]))[None],
                          extents=np.array([[0.06, 0.05, 0.14]]), joint_type=(), joint_axis=np.zeros((0, 3)),
                          joint_origin=np.zeros((0, 3)), joint_state=np.zeros(0))


def test_the_planner_steers_round_a_neighbour_in_the_way(arm):
    planner = GraspPlanner("box", arm, CONFIG)
    free = planner(Points(np.zeros((0, 3))), box_estimate())
    assert isinstance(free, GraspPlan), free.detail
    # A neighbour where the chosen grasp's fingers would go: another grasp, clear of it, or none.
    T = free.candidate.T_world_tcp
    finger = T[:3, 3] + T[:3, 1] * (free.candidate.width / 2 + 0.01)
    neighbour = finger + np.random.default_rng(0).uniform(-0.01, 0.01, (40, 3))
    plan = planner(Points(np.zeros((0, 3)), neighbour), box_estimate())
    assert free.candidate.label not in {c.label for c in plan.candidates}
    if isinstance(plan, GraspPlan):
        assert hand_hits(plan.candidate.T_world_tcp, plan.candidate.width, neighbour, CONFIG.pregrasp_distance,
                         CONFIG.obstacle_margin, between=True) <= CONFIG.obstacle_tolerance
    # Walled off from the robot: no motion gets there, and the failure says why.
    failure = planner(Points(np.zeros((0, 3)), wall(0.36)), box_estimate())
    assert isinstance(failure, PlanFailure) and failure.reason is Reason.COLLISION, failure.detail
    assert "would hit an observed object" in failure.detail
    # The obstacles are a planner input like any other: the same call without them plans again.
    again = planner(Points(np.zeros((0, 3))), dataclasses.replace(box_estimate()))
    assert isinstance(again, GraspPlan) and again.candidate.label == free.candidate.label


def test_a_free_motion_blocked_low_goes_round_above(ik):
    arm = ArmModel(ik, rng=np.random.default_rng(0))  # its own IK restarts: the paths below are these
    c = Candidate(tcp_pose(np.array([0.5, 0.0, 0.05]), DOWN, Y), 0.05, 1.0, "top")
    (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], CONFIG)
    direct = check_reach(arm, c, q_grasp, CONFIG, False)
    assert [p.name for p in direct.phases] == ["open", "pregrasp", "approach"]
    # A neighbour where the joint-space swing from home dips low on its way to the pre-grasp.
    blob = np.array([0.43, -0.031, 0.098]) + np.random.default_rng(0).uniform(-0.01, 0.01, (30, 3))
    path = np.linspace(arm.current_q(), direct.q_first, 20)
    assert clutter_hits(arm, path, c.width, Clutter(others=blob), CONFIG, free=True) > CONFIG.obstacle_tolerance
    around = check_reach(arm, c, q_grasp, CONFIG, False, Clutter(others=blob))
    assert not isinstance(around, PlanFailure), around.detail
    assert [p.name for p in around.phases] == ["open", "via", "pregrasp", "approach"]
