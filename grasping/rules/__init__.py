"""Grasp rules per category, in an explicit registry: `GRASP_RULES[category](estimate, points, context)`.

A rule is a pure function of the estimate (world frame), the observed points and a `RuleContext`
(the planner's settings, the robot base, the joint to open); it returns unfiltered, scored
`Candidate`s. The planner filters them by clearance and reachability. Part frames are the
estimate's: canonical axes, origin at the part's box centre, z up, +x front.

Adding a category: write `def rule(estimate, points, ctx) -> list[Candidate]` in `pick.py` or
`opening.py` (or a new module imported at the bottom of this file), decorate it with
`@register_rule("name")`, and give it a test in tests/grasping/test_rules.py.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from grasping.estimators import ObjectEstimate
from grasping.gripper import UP, horizontal, tcp_pose
from grasping.plan_types import Candidate, PlannerConfig
from sim.geometry import axis_angle_to_matrix, invert_transform, transform_points


@dataclass(frozen=True)
class RuleContext:
    """What a rule may use besides the estimate and the points.

    Attributes:
        config: the planner's settings (widths, clearances).
        T_world_base: (4, 4) the robot base: side and rim grasps face it.
        joint: open tasks: the joint to open (its child part is the one grasped).
    """

    config: PlannerConfig = field(default_factory=PlannerConfig)
    T_world_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    joint: int | None = None

    @property
    def base(self) -> np.ndarray:
        """(3,) the robot base's position."""
        return self.T_world_base[:3, 3]


Rule = Callable[[ObjectEstimate, np.ndarray, RuleContext], "list[Candidate]"]

GRASP_RULES: dict[str, Rule] = {}


def register_rule(category: str) -> Callable[[Rule], Rule]:
    """Decorator: make the function the grasp rule of `category` (one rule per category)."""

    def register(rule: Rule) -> Rule:
        if category in GRASP_RULES:
            raise ValueError(f"category {category!r} already has a grasp rule ({GRASP_RULES[category].__name__}).")
        GRASP_RULES[category] = rule
        return rule

    return register


def rule_for(category: str) -> Rule:
    """The registered rule of `category`; a one-line ValueError naming the known ones otherwise."""
    try:
        return GRASP_RULES[category]
    except KeyError:
        raise ValueError(f"no grasp rule for category {category!r} (rules exist for: "
                         f"{', '.join(sorted(GRASP_RULES))}).") from None


# Shared geometry of the rules ------------------------------------------------------------------


def root(estimate: ObjectEstimate, p: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(3, 3) rotation, (3,) centre and (3,) extents of part p's estimated box."""
    T = estimate.T_world_part[p]
    return T[:3, :3], T[:3, 3], estimate.extents[p]


def part_points(estimate: ObjectEstimate, points_world: np.ndarray, margin: float = 0.01) -> np.ndarray:
    """(N,) index of the part whose (grown) box each point lies in, nearest box centre on ties; -1 none."""
    N, P = len(points_world), estimate.num_parts
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    excess = np.empty((N, P))
    for p in range(P):
        local = transform_points(invert_transform(estimate.T_world_part[p]), points_world)
        excess[:, p] = (np.abs(local) - estimate.extents[p] / 2).max(axis=1)
    best = np.argmin(excess, axis=1)
    return np.where(excess[np.arange(N), best] <= margin, best, -1)


def observed_top(estimate: ObjectEstimate, points: np.ndarray) -> float:
    """World z of the object's top: the observed cloud's (its 99th percentile), which the camera
    above sees directly, else the estimated box's. The estimated height of a tall box can be 4 cm
    short, which would close the fingers inside it."""
    R, c, e = root(estimate)
    estimated = float(c[2] + np.abs(R[2]) @ e / 2)
    if len(points) < 20:
        return estimated
    return float(np.percentile(points[:, 2], 99))


def upright(R: np.ndarray) -> bool:
    """Whether the estimated up axis (R's z) points within 35 deg of world up."""
    return R[2, 2] > np.cos(np.radians(35))


def axis_upright(R: np.ndarray) -> np.ndarray | None:
    """For a solid symmetric about its z axis: (3, 3) R with z turned to point up (R Rx(pi) when it
    points down: a can standing on its lid is the same cylinder), if the estimated symmetry axis
    lies within 35 deg of vertical either way; None for a lying (or leaning) one."""
    if abs(R[2, 2]) <= np.cos(np.radians(35)):
        return None
    return R if R[2, 2] > 0 else R @ np.diag([1.0, -1.0, -1.0])


def top_down_ring(center: np.ndarray, z: float, width: float, label: str, score: float,
                  n: int = 12) -> list[Candidate]:
    """Top-down grasps at (center x, y, z), the closing axis turned through half a turn."""
    out = []
    for k in range(n):  # a parallel gripper repeats after pi
        a = np.pi * k / n
        T = tcp_pose(np.array([center[0], center[1], z]), -UP, [np.cos(a), np.sin(a), 0.0])
        out.append(Candidate(T, width, score, f"{label}{k}"))
    return out


def side_grasps(center: np.ndarray, z: float, width: float, label: str, score: float,
                base: np.ndarray) -> list[Candidate]:
    """Approaches from the robot's side, fanned out by up to 50 degrees and pitched down.

    The closing axis stays horizontal, so the pads still meet an upright body along vertical
    lines; the pitch is what the arm needs: its wrist cannot point level this low and this near.
    """
    toward = horizontal(center - base)
    out = []
    k = 0
    for pitch in (35.0, 50.0, 15.0):
        for deg in (0, -25, 25, -50, 50):
            d = axis_angle_to_matrix(UP, np.radians(deg)) @ toward
            closing = np.cross(UP, d)
            approach = axis_angle_to_matrix(closing, np.radians(pitch)) @ d
            T = tcp_pose(np.array([center[0], center[1], z]), approach, closing)
            out.append(Candidate(T, width, score - 0.002 * abs(deg) - 0.001 * abs(pitch - 35), f"{label}{k}"))
            k += 1
    return out


# The rules register themselves on import.
from grasping.rules import opening, pick  # noqa: E402,F401

__all__ = ["GRASP_RULES", "Rule", "RuleContext", "register_rule", "rule_for", "part_points", "root",
           "observed_top", "upright", "axis_upright", "top_down_ring", "side_grasps"]
