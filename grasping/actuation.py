"""The hand's path while it moves a grasped part about its joint: an arc about a hinge, a line along a slide."""
from __future__ import annotations

import numpy as np

from grasping.estimators import ObjectEstimate
from sim.geometry import axis_angle_to_matrix, make_transform


def joint_motion(joint_type: str, axis: np.ndarray, origin: np.ndarray, amount: float) -> np.ndarray:
    """(4, 4) world motion of a part turned (radians) or slid (metres) by `amount` about a joint line."""
    axis = np.asarray(axis, dtype=np.float64)
    if joint_type == "revolute":
        R = axis_angle_to_matrix(axis / np.linalg.norm(axis), amount)
        return make_transform(R, origin - R @ origin)
    return make_transform(np.eye(3), axis / np.linalg.norm(axis) * amount)


def hand_motion(joint_type: str, axis: np.ndarray, origin: np.ndarray, amount: float, T_world_tcp: np.ndarray,
                follow: float = 1.0) -> np.ndarray:
    """(4, 4) the TCP pose after the part moves by `amount` about its joint, the TCP carried with
    the part and turned back about the joint axis, through the TCP, by (1 - follow) * amount."""
    T = joint_motion(joint_type, axis, origin, amount) @ T_world_tcp
    if joint_type == "revolute" and follow != 1.0:
        a = np.asarray(axis, dtype=np.float64)
        T[:3, :3] = axis_angle_to_matrix(a / np.linalg.norm(a), -(1.0 - follow) * amount) @ T[:3, :3]
    return T


def actuation_waypoints(T_world_tcp: np.ndarray, estimate: ObjectEstimate, joint: int, target: float,
                        step: float, follow: float = 1.0) -> list[tuple[np.ndarray, float]]:
    """(TCP pose, joint state) pairs from `T_world_tcp` that move the grasped part along the
    estimated joint to `target` in segments of at most `step` (rad | m), the hand turning by
    `follow` times the hinge's rotation."""
    typ = estimate.joint_type[joint]
    axis, origin = estimate.joint_axis[joint], estimate.joint_origin[joint]
    state = float(estimate.joint_state[joint])
    delta = target - state
    if delta <= 0:
        return []
    n = max(1, int(np.ceil(delta / step)))
    return [(hand_motion(typ, axis, origin, delta * k / n, T_world_tcp, follow), state + delta * k / n)
            for k in range(1, n + 1)]


__all__ = ["joint_motion", "hand_motion", "actuation_waypoints"]
