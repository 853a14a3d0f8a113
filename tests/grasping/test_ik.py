"""IK: accuracy on reachable poses, joint limits, nearest-solution choice, failure, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.robot import HOME_Q
from sim.geometry import invert_transform, rotation_angle_deg


def test_ik_reaches_random_reachable_poses_within_limits(ik, scene):
    rng = np.random.default_rng(2)
    q_true = ik.sample_configurations(rng, 48)
    targets = ik.fk(q_true)
    res = ik.solve(targets, q_seed=np.array(HOME_Q), rng=rng)
    assert res.q.shape == (48, 7) and res.success.shape == (48,)
    assert res.success.mean() >= 0.97  # measured 100% on this seed
    ok = res.success
    assert np.all(res.pos_err[ok] < 1e-3) and np.all(res.rot_err_deg[ok] < 1.0)
    assert np.all(ik.within_limits(res.all_q))  # every restart, not only the chosen one
    assert np.all(ik.within_limits(res.q[ok], margin=ik.config.limit_margin - 1e-9))
    # Independent check: pybullet, put at the solution, shows the target TCP pose.
    robot = scene.robot
    for q, T in zip(res.q[ok][:10], targets[ok][:10]):
        robot.reset(q)
        T_pb = invert_transform(robot.T_world_base) @ robot.T_world_tcp()
        assert np.linalg.norm(T_pb[:3, 3] - T[:3, 3]) < 1e-3
        assert rotation_angle_deg(T_pb[:3, :3], T[:3, :3]) < 1.0


def test_ik_prefers_the_solution_nearest_the_seed(ik):
    rng = np.random.default_rng(3)
    q_true = ik.sample_configurations(rng, 8)
    q_seed = np.clip(q_true + rng.normal(0.0, 0.05, q_true.shape), ik.lower + 0.02, ik.upper - 0.02)
    res = ik.solve(ik.fk(q_true), q_seed=q_seed, rng=rng)
    assert res.success.all()
    # The seed's own basin wins over far-away restarts: the solution stays near the seed.
    assert np.all(np.linalg.norm(res.q - q_seed, axis=1) < 0.5)


def test_unreachable_pose_reports_failure(ik):
    rng = np.random.default_rng(4)
    T = ik.fk(np.array(HOME_Q))
    T[:3, 3] = [1.5, 0.0, 0.4]  # beyond the Panda's ~0.85 m reach
    res = ik.solve(T, q_seed=np.array(HOME_Q), rng=rng, num_restarts=4)
    assert res.success.shape == (1,) and not res.success[0]
    assert res.pos_err[0] > 0.3
    assert np.all(ik.within_limits(res.all_q))


def test_ik_input_validation(ik):
    with pytest.raises(ValueError, match="rng"):
        ik.solve(ik.fk(np.array(HOME_Q)), q_seed=None, rng=None)


def test_ik_is_deterministic_for_a_seed(ik):
    q_true = ik.sample_configurations(np.random.default_rng(5), 6)
    a = ik.solve(ik.fk(q_true), q_seed=np.array(HOME_Q), rng=np.random.default_rng(9))
    b = ik.solve(ik.fk(q_true), q_seed=np.array(HOME_Q), rng=np.random.default_rng(9))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.success, b.success)
