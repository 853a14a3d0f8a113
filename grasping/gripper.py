"""The Panda hand's geometry: TCP poses, finger and hand boxes, their clearance from the table and points.

Pure numpy, no simulator. TCP frame (`grasping.robot`): z = approach, y = closing direction,
x = y cross z; the pads sit at the TCP, the fingertips `FINGER_TIP` beyond it along z. The boxes
below bound pybullet_data's panda collision meshes.
"""
from __future__ import annotations

import numpy as np

from sim.geometry import invert_transform, make_transform, transform_points

FINGER_TIP = 0.0088  # fingertips beyond the TCP along the approach axis
FINGER_HALF_X = 0.0105  # half the finger's width (TCP x)
FINGER_THICKNESS = 0.022  # outward from the pad face (TCP y)
FINGER_BACK = 0.045  # finger length behind the TCP, to the hand
HAND_HALF = (0.032, 0.104)  # the hand's half sizes along TCP x and y
HAND_FRONT = 0.037  # the hand's face lies this far behind the TCP
HAND_DEPTH = 0.09  # from the hand's face to its back (the wrist flange)
PAD_DEPTH = 0.0095  # the pads' extent behind the TCP: what lies between them is closed on

UP = np.array([0.0, 0.0, 1.0])


# TCP poses ------------------------------------------------------------------------------------


def tcp_pose(position: np.ndarray, approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """(4, 4) TCP pose at `position` with z along `approach` and y along `closing` (orthogonalised)."""
    z = np.asarray(approach, dtype=np.float64)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=np.float64)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    return make_transform(np.stack([np.cross(y, z), y, z], axis=-1), np.asarray(position, dtype=np.float64))


def retreat(T: np.ndarray, distance: float) -> np.ndarray:
    """The pose moved back by `distance` along its approach (z) axis."""
    out = T.copy()
    out[:3, 3] -= distance * T[:3, 2]
    return out


def raised(T: np.ndarray, dz: float) -> np.ndarray:
    """The pose moved up by `dz` along world z."""
    out = T.copy()
    out[2, 3] += dz
    return out


def withdrawn(T_world_tcp: np.ndarray, T_world_base: np.ndarray, distance: float) -> np.ndarray:
    """The pose (4, 4) moved `distance` (m) level towards the robot base (its orientation kept)."""
    out = np.array(T_world_tcp, dtype=np.float64)
    towards = np.asarray(T_world_base, dtype=np.float64)[:2, 3] - out[:2, 3]
    norm = float(np.linalg.norm(towards))
    if norm > 1e-9:
        out[:2, 3] += min(distance, norm) * towards / norm
    return out


def flipped(T: np.ndarray) -> np.ndarray:
    """The pose turned by pi about its approach axis: a parallel gripper's twin of the same grasp."""
    out = T.copy()
    out[:3, :2] = -out[:3, :2]
    return out


def horizontal(v: np.ndarray) -> np.ndarray:
    """The unit horizontal part of `v` (world x when `v` is vertical)."""
    v = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


# Clearance ------------------------------------------------------------------------------------


def hand_hits(T_world_tcp: np.ndarray, width: float, points_world: np.ndarray, sweep: float = 0.0,
              margin: float = 0.0, between: bool = False) -> np.ndarray:
    """Points inside the open fingers or the hand of each pose, swept back `sweep` along its approach.

    Args:
        T_world_tcp: (..., 4, 4) hand poses. width: the opening (m). points_world: (N, 3).
        sweep: how far back along the approach the boxes extend (m): the corridor of a straight
            approach ending at the pose.
        margin: every box grown by this much on each side (m).
        between: count the closing region between the pads too (a neighbour there is closed on).

    Returns:
        (...) int64 counts.
    """
    T = np.asarray(T_world_tcp, dtype=np.float64)
    batch = T.shape[:-2]
    pts = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(batch, dtype=np.int64)
    T = T.reshape(-1, 4, 4)
    R, t = T[:, :3, :3], T[:, :3, 3]
    p = np.einsum("kji,knj->kni", R, pts[None] - t[:, None])  # (K, N, 3) in each TCP frame
    x, y, z = np.abs(p[..., 0]), np.abs(p[..., 1]), p[..., 2]
    inner = -1.0 if between else width / 2 - margin
    fingers = ((x < FINGER_HALF_X + margin) & (y > inner) & (y < width / 2 + FINGER_THICKNESS + margin)
               & (z < FINGER_TIP + margin) & (z > -FINGER_BACK - sweep - margin))
    hand = ((x < HAND_HALF[0] + margin) & (y < HAND_HALF[1] + margin)
            & (z < -HAND_FRONT + margin) & (z > -HAND_FRONT - HAND_DEPTH - sweep - margin))
    return np.sum(fingers | hand, axis=-1).reshape(batch)


def finger_collisions(T_world_tcp: np.ndarray, width: float, points_world: np.ndarray, sweep: float) -> int:
    """Observed points inside either open finger or the hand of a (4, 4) grasp, swept back
    `sweep` along the approach (the object's own points: those between the pads do not count)."""
    return int(hand_hits(T_world_tcp, width, points_world, sweep))


def points_between(T_world_tcp: np.ndarray, width: float, points_world: np.ndarray) -> int:
    """Observed points (N, 3) in the closing region between the pads of a (4, 4) grasp."""
    if len(points_world) == 0:
        return 0
    p = transform_points(invert_transform(T_world_tcp), points_world)
    return int(np.sum((np.abs(p[:, 0]) < FINGER_HALF_X) & (np.abs(p[:, 1]) < width / 2)
                      & (p[:, 2] < FINGER_TIP) & (p[:, 2] > -PAD_DEPTH)))


def hand_corners(width: float, back: bool) -> np.ndarray:
    """(M, 3) TCP-frame corners of the open fingers and the hand's face (and its back if `back`)."""
    xs = (-FINGER_HALF_X, FINGER_HALF_X)
    ys = (-width / 2 - FINGER_THICKNESS, width / 2 + FINGER_THICKNESS)
    corners = [[x, y, z] for x in xs for y in ys for z in (-FINGER_BACK, FINGER_TIP)]
    faces = (-HAND_FRONT, -HAND_FRONT - HAND_DEPTH) if back else (-HAND_FRONT,)
    corners += [[x, y, z] for x in (-HAND_HALF[0], HAND_HALF[0]) for y in (-HAND_HALF[1], HAND_HALF[1]) for z in faces]
    return np.asarray(corners)


def lowest_z(T_world_tcp: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses, (M, 3) TCP-frame corners -> (...) world z of the lowest corner."""
    return (T_world_tcp[..., 2:3, :3] @ corners.T + T_world_tcp[..., 2:3, 3:]).min(axis=(-2, -1))


def lowest_finger_z(T_world_tcp: np.ndarray, width: float) -> float:
    """World z of the lowest corner of the open fingers and the hand's face."""
    return float(lowest_z(np.asarray(T_world_tcp), hand_corners(width, back=False)))


def lowest_hand_z(T_world_tcp: np.ndarray, width: float) -> np.ndarray:
    """(..., 4, 4) -> (...) world z of the lowest point of the open fingers and the whole hand
    (its face and back)."""
    return lowest_z(np.asarray(T_world_tcp), hand_corners(width, back=True))


__all__ = ["FINGER_TIP", "FINGER_HALF_X", "FINGER_THICKNESS", "FINGER_BACK", "HAND_HALF", "HAND_FRONT", "HAND_DEPTH",
           "UP", "tcp_pose", "retreat", "raised", "withdrawn", "flipped", "horizontal", "hand_hits", "finger_collisions", "points_between",
           "hand_corners", "lowest_z", "lowest_finger_z", "lowest_hand_z"]
