"""The joint-space search of free motions (`grasping.free_motion`) on small configuration spaces
whose free space is known, then in the planner: a free motion walled off both ways goes round."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grasping.feasibility import ArmModel, Clutter, check_reach, clutter_hits, path_clear, reachable_grasps
from grasping.free_motion import FreeMotionConfig, connect, densify, edge_points, edge_valid, shortcut
from grasping.gripper import tcp_pose
from grasping.plan_types import Candidate, PlanFailure, PlannerConfig

LOWER, UPPER = np.zeros(2), np.ones(2)


def wall_with_gap(q: np.ndarray) -> np.ndarray:
    """The unit square less a wall at 0.4 < x < 0.6 that stops at y = 0.8: (M, 2) -> (M,)."""
    q = np.atleast_2d(q)
    return ~((q[:, 0] > 0.4) & (q[:, 0] < 0.6) & (q[:, 1] < 0.8))


def closed_wall(q: np.ndarray) -> np.ndarray:
    q = np.atleast_2d(q)
    return ~((q[:, 0] > 0.4) & (q[:, 0] < 0.6))


def test_edge_points_are_no_further_apart_than_the_resolution_and_keep_the_ends():
    a, b = np.array([0.0, 0.0]), np.array([1.0, -0.25])
    pts = edge_points(a, b, 0.1)
    np.testing.assert_array_equal(pts[0], a)
    np.testing.assert_array_equal(pts[-1], b)
    assert np.abs(np.diff(pts, axis=0)).max() <= 0.1 + 1e-12
    assert len(edge_points(a, a, 0.1)) == 2  # a zero-length edge still tests its end
    corner = densify(np.stack([a, b, np.array([1.0, 0.5])]), 0.1)
    assert np.abs(np.diff(corner, axis=0)).max() <= 0.1 + 1e-12
    assert any(np.array_equal(q, b) for q in corner)  # the waypoint itself, not cut across


def test_connect_goes_through_the_gap_with_every_edge_valid():
    start, goal = np.array([0.1, 0.1]), np.array([0.9, 0.1])
    assert not edge_valid(start, goal, wall_with_gap, 0.04)
    for seed in range(5):
        path = connect(start, goal, wall_with_gap, LOWER, UPPER, np.random.default_rng(seed))
        assert path is not None
        np.testing.assert_array_equal(path[0], start)
        np.testing.assert_array_equal(path[-1], goal)
        assert all(edge_valid(a, b, wall_with_gap, 0.04) for a, b in zip(path[:-1], path[1:]))
        dense = densify(path, 0.04)
        assert dense[:, 1].max() >= 0.8  # over the wall's end: the only way across


def test_connect_is_the_straight_line_where_that_is_clear_and_none_where_nothing_is():
    rng = np.random.default_rng(0)
    path = connect(np.array([0.1, 0.1]), np.array([0.3, 0.9]), wall_with_gap, LOWER, UPPER, rng)
    assert path.shape == (2, 2)
    cfg = FreeMotionConfig(max_samples=100)
    assert connect(np.array([0.1, 0.1]), np.array([0.9, 0.1]), closed_wall, LOWER, UPPER, rng, cfg) is None
    assert connect(np.array([0.5, 0.1]), np.array([0.9, 0.1]), wall_with_gap, LOWER, UPPER, rng) is None  # starts in it


def test_connect_replays_with_the_same_seed():
    start, goal = np.array([0.1, 0.1]), np.array([0.9, 0.1])
    a = connect(start, goal, wall_with_gap, LOWER, UPPER, np.random.default_rng(3))
    b = connect(start, goal, wall_with_gap, LOWER, UPPER, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


def test_shortcut_drops_detours_and_keeps_the_path_valid():
    zigzag = np.array([[0.1, 0.1], [0.2, 0.5], [0.1, 0.9], [0.3, 0.95], [0.7, 0.9], [0.9, 0.5], [0.9, 0.1]])
    short = shortcut(zigzag, wall_with_gap, np.random.default_rng(0), FreeMotionConfig(shortcuts=200))
    assert len(short) < len(zigzag)
    np.testing.assert_array_equal(short[[0, -1]], zigzag[[0, -1]])
    assert all(edge_valid(a, b, wall_with_gap, 0.04) for a, b in zip(short[:-1], short[1:]))


# In the planner ----------------------------------------------------------------------------------

X, Z, DOWN = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])


def _boxes(centres, half: float, n: int, rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([np.asarray(c) + rng.uniform(-half, half, (n, 3)) for c in centres])


HAND_AT = np.array([0.45, 0.0, 0.2])  # the start: the hand level, fingers along +x


def _walled_off(ik):
    """The hand level at 20 cm, a roof of points just above its fingers (so it cannot rise) and a
    blob where the joint-space line to the pose above the goal passes. Returns the start joints,
    a top grasp beside the blob, and the points."""
    home = ArmModel(ik, rng=np.random.default_rng(0))
    q_start = home.solve_ik(tcp_pose(HAND_AT, X, Z), num_restarts=4).q[0]
    c = Candidate(tcp_pose(np.array([0.45, -0.3, 0.05]), DOWN, X), 0.05, 1.0, "top")
    rng = np.random.default_rng(0)
    roof = _boxes([[0.5 + dx, dy, 0.30] for dx in (0.0, 0.03, 0.06) for dy in (-0.06, -0.03, 0.0, 0.03, 0.06)], 0.01, 40, rng)
    blob = _boxes([[0.455, -0.10, 0.22]], 0.02, 100, rng)
    return q_start, c, np.concatenate([roof, blob])


def test_a_free_motion_walled_off_both_ways_is_searched_round(ik):
    """Only the search gets there."""
    q_start, c, points = _walled_off(ik)
    clutter = Clutter(others=points)

    def reach(config: PlannerConfig):
        arm = ArmModel(ik, rng=np.random.default_rng(0), q_now=q_start)
        (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], config)
        return arm, check_reach(arm, c, q_grasp, config, False, clutter)

    _, without = reach(dataclasses.replace(PlannerConfig(), free_motion=FreeMotionConfig(max_samples=0)))
    assert isinstance(without, PlanFailure) and "would hit an observed object" in without.detail
    config = PlannerConfig()
    arm, found = reach(config)
    assert not isinstance(found, PlanFailure), found.detail
    assert [p.name for p in found.phases] == ["open", "via", "pregrasp", "approach"]
    assert len(found.q_way) >= 1
    # The motion the episode runs (waypoints, then the move's goal) misses the points and the table.
    waypoints = np.concatenate([[q_start], found.q_way, [found.q_first]])
    dense = densify(waypoints, 0.01)
    assert clutter_hits(arm, dense, c.width, clutter, config, True) <= config.obstacle_tolerance
    assert path_clear(arm, dense, config)
    # The search draws from its ends alone: the same call plans the same waypoints.
    _, again = reach(config)
    np.testing.assert_array_equal(again.q_way, found.q_way)


def test_no_search_starts_with_the_targets_points_between_the_open_fingers(ik):
    """A hand that has just let go of a door's edge would drag it along a searched path: the
    target's points between the pads block the search as the others' do, though a straight free
    motion does not count them there (its goal, the pre-grasp, is clear of them by design)."""
    q_start, c, points = _walled_off(ik)
    edge = HAND_AT + np.array([0.01, 0.0, 0.0]) + np.random.default_rng(1).uniform(-0.004, 0.004, (20, 3))
    arm = ArmModel(ik, rng=np.random.default_rng(0), q_now=q_start)
    (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], PlannerConfig())
    assert clutter_hits(arm, q_start[None], c.width, Clutter(target=edge), PlannerConfig(), True) == 0
    failure = check_reach(arm, c, q_grasp, PlannerConfig(), False, Clutter(others=points, target=edge))
    assert isinstance(failure, PlanFailure) and "would hit an observed object" in failure.detail


@pytest.mark.parametrize("bad", [-1, 0])
def test_free_motion_config_rejects_no_budget_for_steps(bad):
    with pytest.raises(ValueError, match="FreeMotionConfig"):
        FreeMotionConfig(extend=bad)
