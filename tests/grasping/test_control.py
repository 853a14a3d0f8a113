"""Motion and gripper in simulation: timing, closing width, a scripted pick, failures, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.control import Controller, ControllerConfig, min_jerk
from grasping.types import Grasp, Phase, PhaseKind, Plan, Reason
from tests.grasping.helpers import make_scene, top_down

BOX_XY = (0.5, 0.0)


def _controller(scene, ik, seed: int = 0, **kwargs) -> Controller:
    return Controller(scene.robot, ik, rng=np.random.default_rng(seed), **kwargs)


def _start_above(ctl: Controller, xy, height: float = 0.15) -> None:
    """Teleport the arm to a top-down pose above `xy` (skips the long free motion from home)."""
    res = ctl.solve_ik(top_down([xy[0], xy[1], height]), q_seed=ctl.robot.home_q)
    assert res.success[0]
    ctl.robot.reset(res.q[0])


def _twins(T: np.ndarray) -> np.ndarray:
    """(2, 4, 4): a top-down pose and its twin turned by pi, which a parallel gripper can't tell apart."""
    return np.stack([T, Grasp(T, 0.0).flipped().T_world_tcp])


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    T = T.copy()
    T[2, 3] += dz
    return T


def pick_plan(xy, box_size: float, lift: float = 0.15, yaw: float = 0.0) -> Plan:
    """Open, pre-grasp 12 cm above, straight down, close, straight up by `lift`, hold 2 s."""
    grasp = Grasp(top_down([xy[0], xy[1], box_size / 2], yaw=yaw), width=0.08)
    return Plan(
        phases=(
            Phase("open", PhaseKind.OPEN, width=grasp.width),
            Phase("pregrasp", PhaseKind.MOVE, T_world_tcp=_twins(_raised(grasp.T_world_tcp, 0.12))),
            Phase("approach", PhaseKind.LINEAR, T_world_tcp=_twins(grasp.T_world_tcp)),
            Phase("close", PhaseKind.CLOSE),
            Phase("lift", PhaseKind.LINEAR, T_world_tcp=_twins(_raised(grasp.T_world_tcp, lift))),
            Phase("hold", PhaseKind.HOLD, duration=2.0),
        ),
        grasp=grasp,
    )


def test_min_jerk_profile_boundaries():
    s, ds = min_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0])


def test_joint_motion_respects_velocity_cap_and_calls_back_every_step(scene, ik):
    calls = []
    ctl = _controller(scene, ik, step_callback=lambda c: calls.append(c.robot.joint_velocities()),
                      config=ControllerConfig(max_joint_velocity=0.8))
    q_goal = scene.robot.home_q + np.array([0.6, 0.3, -0.4, 0.3, 0.5, -0.3, 0.8])
    result = ctl.move_to_q(q_goal)
    assert result.ok and result.reason is Reason.SUCCESS
    assert result.q_error < ctl.config.goal_tolerance
    assert len(calls) == ctl.steps > 0
    # Measured joint speeds stay near the cap (position control overshoots it only slightly).
    assert np.abs(np.array(calls)).max() < 0.8 * 1.15


@pytest.mark.parametrize("box_size", [0.03, 0.05, 0.07])
def test_gripper_closes_on_a_box_and_reads_its_width(scene, ik, box_size):
    box = scene.add_box(box_size, BOX_XY)
    ctl = _controller(scene, ik)
    _start_above(ctl, BOX_XY)
    assert ctl.move_linear(top_down([BOX_XY[0], BOX_XY[1], box_size / 2])).ok
    result = ctl.close_gripper()
    assert result.ok
    assert result.width == pytest.approx(box_size, abs=3e-3)
    assert scene.robot.grasped(box)


def test_closing_on_nothing_reads_near_zero_and_is_not_a_grasp(scene, ik):
    box = scene.add_box(0.05, (0.5, 0.3))  # elsewhere on the table
    ctl = _controller(scene, ik)
    _start_above(ctl, BOX_XY)
    result = ctl.close_gripper()
    assert result.ok and result.width < 0.003
    assert not scene.robot.grasped(box)


def _run_pick(ik, seed: int, xy=BOX_XY, yaw: float = 0.0, mass: float = 0.1):
    """A fresh scene, a 5 cm box, the scripted pick; returns what the tests check."""
    s = make_scene()
    box = s.add_box(0.05, xy, mass=mass, yaw=yaw)
    trajectory = []
    ctl = Controller(s.robot, ik, rng=np.random.default_rng(seed), forbidden_bodies=[s.table],
                     step_callback=lambda c: trajectory.append(c.robot.joint_positions()))
    final, results = ctl.run_plan(pick_plan(xy, 0.05, yaw=yaw))
    out = (final, results, s.body_position(box), s.robot.grasped(box), np.array(trajectory))
    s.client.disconnect()
    return out


@pytest.mark.parametrize("xy, yaw, mass", [(BOX_XY, 0.0, 0.1), ((0.4, -0.25), 0.9, 0.5)])
def test_scripted_pick_lifts_and_holds_a_box(ik, xy, yaw, mass):
    final, results, box_pos, held, _ = _run_pick(ik, seed=0, xy=xy, yaw=yaw, mass=mass)
    assert final.ok, final.detail
    assert [r.reason for r in results] == [Reason.SUCCESS] * 6
    assert box_pos[2] > 0.025 + 0.15 - 0.01  # lifted 15 cm (less a little slip allowance)
    assert held  # still between both fingers after 2 s of simulated holding


def test_same_seed_same_trajectory(ik):
    final_a, *_, traj_a = _run_pick(ik, seed=7)
    final_b, *_, traj_b = _run_pick(ik, seed=7)
    assert final_a.ok and final_b.ok
    assert traj_a.shape == traj_b.shape
    np.testing.assert_array_equal(traj_a, traj_b)


def test_unreachable_targets_fail_with_reasons_not_exceptions(scene, ik):
    ctl = _controller(scene, ik)
    far = top_down([1.5, 0.0, 0.3])
    result = ctl.move_to_pose(far)
    assert not result.ok and result.reason is Reason.IK_FAILURE
    _start_above(ctl, BOX_XY)
    result = ctl.move_linear(far)
    assert not result.ok and result.reason is Reason.IK_FAILURE
    assert "%" in result.detail  # says where along the line it failed
    result = ctl.run_phase(Phase("reach", PhaseKind.MOVE, T_world_tcp=far))
    assert result.reason is Reason.IK_FAILURE and "phase 'reach'" in result.detail


def test_touching_a_forbidden_body_ends_the_motion(scene, ik):
    ctl = _controller(scene, ik, forbidden_bodies=[scene.table])
    _start_above(ctl, BOX_XY)
    result = ctl.move_linear(top_down([BOX_XY[0], BOX_XY[1], -0.05]))  # 5 cm into the table
    assert not result.ok and result.reason is Reason.COLLISION
    assert scene.robot.T_world_tcp()[2, 3] > -0.01  # stopped at the surface, not through it


def test_blocked_arm_is_reported_stuck(scene, ik):
    ctl = _controller(scene, ik)  # the table is not forbidden: the arm pushes, then stalls
    _start_above(ctl, BOX_XY)
    result = ctl.move_linear(top_down([BOX_XY[0], BOX_XY[1], -0.10]))
    assert not result.ok and result.reason is Reason.STUCK


def test_timeout(scene, ik):
    ctl = _controller(scene, ik)
    ctl.set_timeout(0.2)
    result = ctl.move_to_q(scene.robot.home_q + 0.5)
    assert not result.ok and result.reason is Reason.TIMEOUT


def test_a_refused_line_leaves_the_arm_where_it_was(scene, ik):
    ctl = _controller(scene, ik)
    _start_above(ctl, BOX_XY)
    q0 = ctl.robot.joint_positions()
    goal = _raised(ctl.T_world_tcp_of(q0), -0.05)
    seen = []
    result = ctl.move_linear(goal, path_check=lambda path: seen.append(path) or "too low")
    assert not result.ok and result.reason is Reason.UNREACHABLE and result.detail == "too low"
    assert len(seen) == 1 and seen[0].shape[1] == 7
    np.testing.assert_allclose(seen[0][0], q0, atol=1e-9)
    np.testing.assert_allclose(ctl.robot.joint_positions(), q0, atol=1e-9)
    assert ctl.move_linear(goal, path_check=lambda path: None).ok
