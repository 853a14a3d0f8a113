"""Grasp rules that place the fingers from the observed points where the estimated box is a few mm off."""
from __future__ import annotations

import numpy as np

from grasping.gripper import FINGER_HALF_X, finger_collisions
from grasping.plan_types import PlannerConfig
from grasping.rules import GRASP_RULES, RuleContext
from grasping.scene import ObjectEstimate
from grasping.success import SuccessConfig
from sim.geometry import make_transform


def estimate(poses: list[tuple[np.ndarray, np.ndarray]], extents: list[tuple[float, float, float]],
             joints: int = 0) -> ObjectEstimate:
    return ObjectEstimate(
        T_world_part=np.stack([make_transform(R, t) for R, t in poses]),
        extents=np.asarray(extents, dtype=np.float64),
        joint_type=("revolute",) * joints, joint_axis=np.tile([0.0, 1.0, 0.0], (joints, 1)),
        joint_origin=np.zeros((joints, 3)), joint_state=np.zeros(joints),
    )


def grid(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], step: float = 0.004) -> np.ndarray:
    axes = [np.arange(lo, hi + 1e-9, step) if hi > lo else np.array([lo]) for lo, hi in (x, y, z)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def rule(category: str, joint: int | None = None):
    """The registered rule, with the default settings (the rules below never ask the robot)."""
    return lambda est, points: GRASP_RULES[category](est, points, RuleContext(PlannerConfig(), joint=joint))


def test_box_grasp_height_and_centre_come_from_the_observed_top():
    """A box 18 cm tall, 6 cm across, estimated 14 cm tall, 5 cm across and 5 mm off-centre."""
    top = 0.18
    points = np.concatenate([grid((0.22, 0.38), (-0.03, 0.03), (top, top)),        # top face
                             grid((0.22, 0.38), (-0.03, -0.03), (0.0, top))])      # a side face
    est = estimate([(np.eye(3), np.array([0.30, 0.005, 0.07]))], [(0.16, 0.05, 0.14)])
    candidates = rule("box")(est, points)
    assert candidates
    for c in candidates:
        assert abs(c.T_world_tcp[2, 3] - (top - 0.02)) < 1e-3
        assert abs(c.T_world_tcp[1, 3]) < 2e-3  # centred on the observed face, not the estimate
        assert c.width >= min(0.06 + 0.02, PlannerConfig().max_width) - 1e-9
        assert finger_collisions(c.T_world_tcp, c.width, points, 0.10) == 0
    # The estimate's own top (0.14) would have closed the fingers inside the box.
    inside = candidates[0].T_world_tcp.copy()
    inside[2, 3] = 0.14 - 0.02
    assert finger_collisions(inside, candidates[0].width, points, 0.10) > 2


def test_scissors_pinch_the_root_blade_not_the_other_one():
    """Open scissors: the root blade along x at |y| < 5 mm, the other blade 3.6 to 4.6 cm to its side."""
    root = grid((-0.08, 0.08), (-0.005, 0.005), (0.003, 0.003), step=0.002)
    other = grid((0.0, 0.08), (0.036, 0.046), (0.003, 0.003), step=0.002)
    points = np.concatenate([root, other])
    est = estimate([(np.eye(3), np.array([0.0, 0.0, 0.003])), (np.eye(3), np.array([0.04, 0.041, 0.003]))],
                   [(0.16, 0.012, 0.006), (0.08, 0.012, 0.006)], joints=1)
    candidates = rule("scissors")(est, points)
    assert candidates
    best = max(candidates, key=lambda c: c.score)  # the 0.72 slice: both blades cross it
    assert abs(best.T_world_tcp[1, 3]) < 1e-3 and best.width < 0.03
    assert finger_collisions(best.T_world_tcp, best.width, points, 0.10) == 0
    # A fixed 3.2 cm opening there puts a finger on the other blade.
    assert finger_collisions(best.T_world_tcp, 0.032, points, 0.10) > 2


def test_scissors_pinch_both_blades_where_they_touch_only_after_the_rest():
    """Near the pivot the two blades touch in the projection: one 2.4 cm run along y. A pinch
    there spans the whole run with its margins (clipped to a single blade's 3.2 cm opening it
    would land on the blades' edges) and ranks after every pinch of the root blade alone."""
    root = grid((-0.08, 0.08), (-0.005, 0.005), (0.003, 0.003), step=0.002)
    near_pivot = grid((0.0, 0.03), (0.005, 0.019), (0.003, 0.003), step=0.002)  # the other blade, touching
    apart = grid((0.03, 0.08), (0.036, 0.046), (0.003, 0.003), step=0.002)
    points = np.concatenate([root, near_pivot, apart])
    est = estimate([(np.eye(3), np.array([0.0, 0.0, 0.003])), (np.eye(3), np.array([0.04, 0.03, 0.003]))],
                   [(0.16, 0.012, 0.006), (0.08, 0.03, 0.006)], joints=1)
    candidates = rule("scissors")(est, points)
    x = np.array([c.T_world_tcp[0, 3] for c in candidates])
    touching = (x > -0.005) & (x < 0.035)  # 1 cm slices holding points of the touching run (x 0 to 3 cm)
    assert touching.any() and (~touching).any()
    both = [c for c, t in zip(candidates, touching) if t]
    alone = [c for c, t in zip(candidates, touching) if not t]
    for c in both:
        assert c.width >= 0.024 + 0.012 - 1e-9 and abs(c.T_world_tcp[1, 3] - 0.007) < 1e-3
        assert c.score < min(a.score for a in alone)
    for c in alone:
        assert abs(c.T_world_tcp[1, 3]) < 1e-3 and c.width < 0.03
    # Those whose fingers miss every point (the planner's filter) include pinches towards the tips.
    clear = [c for c in alone if finger_collisions(c.T_world_tcp, c.width, points, 0.10) == 0]
    assert any(c.T_world_tcp[0, 3] > 0.035 for c in clear)


def test_scissors_lift_clears_the_success_height_hanging_from_the_pinch():
    """A pinch off the centre lets the scissors swing down about the fingers: each lift leaves the
    far end, hanging straight below the pinch, above the success height, and a pinch near the tip
    lifts higher than one near the middle."""
    points = grid((-0.09, 0.09), (-0.005, 0.005), (0.003, 0.003), step=0.002)
    est = estimate([(np.eye(3), np.array([0.0, 0.0, 0.003])), (np.eye(3), np.array([-0.05, 0.03, 0.003]))],
                   [(0.18, 0.012, 0.006), (0.08, 0.012, 0.006)], joints=1)
    candidates = rule("scissors")(est, points)
    assert len(candidates) >= 2
    for c in candidates:
        pinch = c.T_world_tcp[:3, 3]
        reach = np.linalg.norm(points[:, :2] - pinch[:2], axis=1).max()
        lowest_hanging = pinch[2] + max(c.lift, PlannerConfig().lift_height) - reach
        assert lowest_hanging >= SuccessConfig().pick_height
    middle = min(candidates, key=lambda c: abs(c.T_world_tcp[0, 3]))
    tip = max(candidates, key=lambda c: c.T_world_tcp[0, 3])
    assert tip.T_world_tcp[0, 3] > 0.06 and tip.lift > middle.lift + 0.05


def test_laptop_fingers_go_under_the_observed_lid():
    """A closed lid whose estimate sits 6 mm too high: the fingers follow the observed outer face."""
    thickness, lid_z = 0.01, 0.05
    top = lid_z + thickness / 2
    points = np.concatenate([grid((0.0, 0.15), (-0.1, 0.1), (top, top)),          # outer face
                             grid((0.15, 0.15), (-0.1, 0.1), (lid_z - 0.004, top))])  # front edge
    base = (np.eye(3), np.array([0.0, 0.0, 0.02]))
    lid = (np.eye(3), np.array([0.0, 0.0, lid_z + 0.006]))
    est = estimate([base, lid], [(0.3, 0.2, 0.03), (0.3, 0.2, thickness)], joints=1)
    candidates = rule("laptop", 0)(est, points)
    assert len(candidates) == 15
    expected_z = top - thickness - FINGER_HALF_X - 0.002
    for c in candidates:
        assert abs(c.T_world_tcp[2, 3] - expected_z) < 1e-3, c.T_world_tcp[2, 3]
    straight = candidates[0]
    assert abs(straight.T_world_tcp[0, 3] - (0.15 - 0.012)) < 2e-3
    assert finger_collisions(straight.T_world_tcp, 0.0, points, 0.10) == 0
