"""Joint friction of the articulated categories: parts stay where they are put, yet can be moved.

PyBullet ignores a URDF's `<dynamics friction>`; the standard stand-in for Coulomb friction is a
VELOCITY_CONTROL motor with target velocity 0 whose force cap is the friction torque (N m) or
force (N): below the cap the joint sticks, above it the joint slides against the cap.

Caps scale with the load each joint carries, so one rule fits a 5 g eyeglass temple and a 2 kg
dishwasher door:
- revolute: `hold_factor` times the largest gravity torque of the child (and everything beyond it)
  about the axis over the joint's range, so the part holds at any state (a lid stays open, a
  bottom-hinged door stays shut or wherever it was left);
- prismatic: `hold_factor` times the child's weight (a drawer stays in or out);
- never below `minimum`; and, where `tip_guard` is set, below the torque at which driving the child
  would tip the free-standing root over its hinge edge (half the sum of the child's and the root's
  gravity torques about the axis), so a robot lifting a laptop lid does not lift the base with it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81


@dataclass(frozen=True)
class JointFriction:
    """Friction rule of one category's joints (see the module docstring)."""

    hold_factor: float
    minimum: float = 0.0  # N m (revolute) or N (prismatic)
    tip_guard: bool = False
    range_samples: int = 9  # joint states sampled over the range for the largest gravity torque

    def __post_init__(self) -> None:
        if self.hold_factor < 0 or self.minimum < 0 or self.range_samples < 2:
            raise ValueError(f"hold_factor and minimum must be >= 0 and range_samples >= 2. Got "
                             f"{self.hold_factor}, {self.minimum}, {self.range_samples}.")


# Every articulated category. Laptop: the lid holds at any angle, 10 % margin (a stiffer hinge
# would tip the light base when the lid is pushed up). Dishwasher: the door holds at any angle,
# 10 % margin (a heavy door: a stiffer hinge pulls the handle out of a 20 N grip). Drawer: half the drawer's weight, a sliding drawer's friction coefficient.
# Eyeglasses and scissors: hold their pose when the object is picked up and carried.
JOINT_FRICTION: dict[str, JointFriction] = {
    "laptop": JointFriction(hold_factor=1.1, tip_guard=True),
    "dishwasher": JointFriction(hold_factor=1.1, minimum=0.05, tip_guard=True),
    "drawer": JointFriction(hold_factor=0.5, minimum=0.2),
    "eyeglasses": JointFriction(hold_factor=1.5, minimum=0.002),
    "scissors": JointFriction(hold_factor=1.5, minimum=0.002),
}


def gravity_torque(mass: float, com: np.ndarray, axis: np.ndarray, origin: np.ndarray) -> float:
    """|Torque| (N m) of gravity (world -z) on a point mass at `com` (3,) about the line (axis, origin)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    arm = np.asarray(com, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    force = np.array([0.0, 0.0, -mass * GRAVITY])
    return float(abs(np.dot(a, np.cross(arm, force))))


def friction_cap(rule: JointFriction, joint_type: str, child_mass: float, child_torques: np.ndarray,
                 root_torque: float) -> float:
    """The motor force cap of one joint.

    Args:
        rule: the category's friction rule.
        joint_type: "revolute" or "prismatic".
        child_mass: kg, the child part (prismatic: its weight sets the cap).
        child_torques: (S,) gravity torques (N m) of the child about the axis at sampled states.
        root_torque: gravity torque (N m) of the root about the same axis at rest (tip guard).
    """
    if joint_type == "prismatic":
        return float(max(rule.hold_factor * child_mass * GRAVITY, rule.minimum))
    hold = rule.hold_factor * float(np.max(child_torques))
    cap = max(hold, rule.minimum)
    if rule.tip_guard:
        cap = min(cap, 0.5 * (float(np.max(child_torques)) + root_torque))
    return float(cap)


__all__ = ["JointFriction", "JOINT_FRICTION", "gravity_torque", "friction_cap"]
