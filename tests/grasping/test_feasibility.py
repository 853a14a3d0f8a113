"""Feasibility checks over the arm's kinematic model alone (no simulator): reachability, the
approach and lift, the arm's clearance from the table, and a whole plan from an estimate."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grasping.estimators import ObjectEstimate
from grasping.control import MotionResult
from grasping.feasibility import ArmModel, arm_height, check_arc, check_lift, check_reach, path_clear, reachable_grasps
from grasping.gripper import tcp_pose
from grasping.plan_types import Candidate, GraspPlan, PlanFailure, PlannerConfig
from grasping.planner import GraspPlanner
from grasping.robot import HOME_Q
from grasping.success import SuccessConfig
from grasping.types import PhaseKind, PhaseRole, Reason
from sim.geometry import make_transform, rotation_angle_deg

CONFIG = PlannerConfig()
DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def arm(ik) -> ArmModel:
    return ArmModel(ik, rng=np.random.default_rng(0))  # base at the world origin, at home


def top_down(x: float, y: float, z: float, label: str = "g") -> Candidate:
    return Candidate(tcp_pose(np.array([x, y, z]), DOWN, np.array([0.0, 1.0, 0.0])), 0.05, 1.0, label)


def test_a_reachable_grasp_has_ik_branches_that_reach_it(arm):
    options = reachable_grasps(arm, [top_down(0.5, 0.0, 0.1)], CONFIG)
    assert not isinstance(options, PlanFailure) and options
    for _, i, twin, q in options:
        assert i == 0 and twin in (0, 1) and arm.ik.within_limits(q)
        T = arm.T_world_tcp_of(q)
        target = top_down(0.5, 0.0, 0.1).T_world_tcp
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-3
        # The twin is the same grasp turned by pi about the approach axis.
        assert rotation_angle_deg(T[:3, :3], target[:3, :3]) == pytest.approx(180.0 * twin, abs=0.5)


def test_an_unreachable_grasp_is_no_grasp(arm):
    failure = reachable_grasps(arm, [top_down(1.6, 0.0, 0.1)], CONFIG)
    assert isinstance(failure, PlanFailure) and failure.reason is Reason.NO_GRASP
    assert failure.detail.startswith("none of 1 candidates is reachable")


def test_reach_and_lift_of_a_reachable_grasp(arm):
    c = top_down(0.5, 0.0, 0.1)
    (_, _, _, q_grasp), *_ = reachable_grasps(arm, [c], CONFIG)
    reach = check_reach(arm, c, q_grasp, CONFIG, staged=False)
    assert not isinstance(reach, PlanFailure), reach.detail
    assert [(p.name, p.kind, p.role) for p in reach.phases] == [
        ("open", PhaseKind.OPEN, PhaseRole.MOTION), ("pregrasp", PhaseKind.MOVE, PhaseRole.PREGRASP),
        ("approach", PhaseKind.LINEAR, PhaseRole.APPROACH)]
    np.testing.assert_allclose(arm.T_world_tcp_of(reach.q_at)[:3, 3], [0.5, 0.0, 0.1], atol=1e-3)
    np.testing.assert_allclose(arm.T_world_tcp_of(reach.q_first)[:3, 3], [0.5, 0.0, 0.2], atol=1e-3)
    T_lift = check_lift(arm, c, reach.q_at, CONFIG)
    np.testing.assert_allclose(T_lift[:3, 3], [0.5, 0.0, 0.1 + CONFIG.lift_height])
    # A candidate that asks for more lifts higher; one that asks for less still lifts lift_height.
    high = check_lift(arm, dataclasses.replace(c, lift=CONFIG.lift_height + 0.05), reach.q_at, CONFIG)
    np.testing.assert_allclose(high[:3, 3], [0.5, 0.0, 0.1 + CONFIG.lift_height + 0.05])
    low = check_lift(arm, dataclasses.replace(c, lift=0.05), reach.q_at, CONFIG)
    np.testing.assert_allclose(low[:3, 3], [0.5, 0.0, 0.1 + CONFIG.lift_height])


def test_a_pregrasp_in_the_table_is_rejected(arm):
    # An approach from below (TCP z up): the pre-grasp 10 cm under the grasp is under the table top.
    c = Candidate(tcp_pose(np.array([0.5, 0.0, 0.05]), -DOWN, np.array([0.0, 1.0, 0.0])), 0.05, 1.0, "below")
    failure = check_reach(arm, c, np.asarray(HOME_Q), CONFIG, staged=False)
    assert isinstance(failure, PlanFailure) and failure.reason is Reason.COLLISION and "in the table" in failure.detail


def test_arm_clearance_follows_the_table(ik):
    path = np.linspace(HOME_Q, HOME_Q, 3)
    on_table = ArmModel(ik)
    assert path_clear(on_table, path, CONFIG)
    sunk = ArmModel(ik, T_world_base=make_transform(np.eye(3), np.array([0.0, 0.0, -0.6])))  # the elbow under the top
    arm_z, wrist_z = arm_height(sunk, path)
    np.testing.assert_allclose(arm_z, arm_height(on_table, path)[0] - 0.6, atol=1e-12)
    assert not path_clear(sunk, path, CONFIG)


class Points:
    """What the planner reads of an observation: the object's points and the obstacles'."""

    def __init__(self, points: np.ndarray, obstacles: np.ndarray | None = None):
        self.points = points
        self.obstacles = np.zeros((0, 3)) if obstacles is None else obstacles

    def points_world(self) -> np.ndarray:
        return self.points


def test_a_whole_pick_plan_without_a_simulator(ik):
    est = ObjectEstimate(T_world_part=make_transform(np.eye(3), np.array([0.5, 0.0, 0.07]))[None],
                         extents=np.array([[0.06, 0.05, 0.14]]), joint_type=(), joint_axis=np.zeros((0, 3)),
                         joint_origin=np.zeros((0, 3)), joint_state=np.zeros(0))
    success = SuccessConfig(hold_time=1.5)
    planner = GraspPlanner("box", ArmModel(ik, rng=np.random.default_rng(0)), CONFIG, success)
    plan = planner(Points(np.zeros((0, 3))), est)
    assert isinstance(plan, GraspPlan), plan.detail
    names = [p.name for p in plan.plan.phases]
    assert names[0] == "open" and names[-4:] == ["approach", "close", "lift", "hold"]
    assert plan.plan.phases[-1].duration == success.hold_time
    # The plan carries every candidate that passed the clearance checks, the chosen one among them.
    assert plan.candidate.label in {c.label for c in plan.candidates} and len(plan.candidates) == 3
    np.testing.assert_allclose(ArmModel(ik).T_world_tcp_of(plan.q_grasp), plan.candidate.T_world_tcp, atol=1e-3)
    # Out of reach, the failure says so and still carries the candidates it rejected.
    T_far = est.T_world_part.copy()
    T_far[0, 0, 3] = 1.7
    failure = planner(Points(np.zeros((0, 3))), dataclasses.replace(est, T_world_part=T_far))
    assert isinstance(failure, PlanFailure) and failure.reason is Reason.NO_GRASP and failure.candidates


class WalledArm(ArmModel):
    """The arm, with the table "reaching" every configuration whose TCP lies behind x = `wall`
    (or, with `ik_wall`, every straight line ending there out of reach)."""

    def __init__(self, ik, wall: float, ik_wall: bool = False):
        super().__init__(ik, rng=np.random.default_rng(0))
        self.wall, self.ik_wall = wall, ik_wall

    def plan_linear(self, T_world_goal, q_start):
        if self.ik_wall and T_world_goal[0, 3] < self.wall:
            return None, MotionResult(False, Reason.IK_FAILURE, "behind the wall")
        return super().plan_linear(T_world_goal, q_start)

    def lowest_link_z(self, q):
        behind = self.T_world_tcp_of(np.asarray(q).reshape(-1, 7))[:, 0, 3] < self.wall
        return np.where(behind, -1.0, super().lowest_link_z(q))


def test_a_pull_the_table_cuts_short_goes_on_in_finer_steps_to_where_the_arm_must_stop(ik):
    # A drawer sliding towards the robot (-x) from a grasp at x = 0.55; configurations behind
    # x = 0.472 are in the table. In 3 cm segments the slide stops at 6 cm; in the finer steps
    # at 7.5 cm.
    kin = WalledArm(ik, wall=0.472)
    c = top_down(0.55, 0.0, 0.15)
    q_at = kin.solve_ik(c.T_world_tcp, q_seed=np.asarray(HOME_Q)).q[0]
    drawer = ObjectEstimate(T_world_part=np.stack([make_transform(np.eye(3), np.array([0.7, 0.0, 0.1]))] * 2),
                            extents=np.full((2, 3), 0.2), joint_type=("prismatic",),
                            joint_axis=np.array([[-1.0, 0.0, 0.0]]), joint_origin=np.zeros((1, 3)), joint_state=np.zeros(1))
    coarse = dataclasses.replace(CONFIG, arc_refine=1)
    reached, _, partial = check_arc(kin, c, q_at, drawer, 0, 0.12, 0.1, (1.0,), coarse)
    assert partial and reached == pytest.approx(0.06)
    reached, _, partial = check_arc(kin, c, q_at, drawer, 0, 0.12, 0.1, (1.0,), CONFIG)
    assert partial and reached == pytest.approx(0.075)
    # Where the goal is in reach, the arc is the plain one.
    assert check_arc(kin, c, q_at, drawer, 0, 0.06, 0.05, (1.0,), CONFIG) == (pytest.approx(0.06), 1.0, False)
    # The edge of reach is not approached in finer steps.
    reach = WalledArm(ik, wall=0.472, ik_wall=True)
    reached, _, partial = check_arc(reach, c, q_at, drawer, 0, 0.12, 0.1, (1.0,), CONFIG)
    assert partial and reached == pytest.approx(0.06)
