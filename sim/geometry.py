"""Pure, batched rigid-body geometry in numpy (float64 in, float64 out unless stated).

Conventions used across the project:
- `T_a_b` is a (..., 4, 4) homogeneous matrix mapping points in frame b to frame a.
- Quaternions are (x, y, z, w), as PyBullet returns them.
- Euler angles (roll, pitch, yaw) rotate about the fixed x, then y, then z axes:
  R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the convention of URDF `rpy` and PyBullet.
- The camera frame is OpenCV: x right, y down, z forward.
"""
from __future__ import annotations

import numpy as np

# Below this cos(pitch) the Euler decomposition is at gimbal lock: roll and yaw are not separable
# and the whole z-rotation goes into yaw (roll = 0). Shared with `perception.geometry`.
GIMBAL_EPS = 1e-9

def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3), (..., 3) -> (..., 4, 4)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (..., 4, 4) transform, using R^T rather than a general inverse."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) to (..., N, 3) points."""
    T = np.asarray(T)
    points = np.asarray(points)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], points) + T[..., None, :3, 3]


def transform_vectors(T: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate (..., N, 3) direction vectors by the rotation part of (..., 4, 4)."""
    return np.einsum("...ij,...nj->...ni", np.asarray(T)[..., :3, :3], np.asarray(vectors))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), any norm > 0 -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    trace = np.einsum("bii->b", m)
    # Shepperd's method: pick the largest of (w, x, y, z) as pivot for numerical stability.
    cand = np.stack(
        [1 + trace, 1 + 2 * m[:, 0, 0] - trace, 1 + 2 * m[:, 1, 1] - trace, 1 + 2 * m[:, 2, 2] - trace], -1
    )
    pivot = np.argmax(cand, axis=-1)
    q = np.zeros((m.shape[0], 4))
    for k in range(4):
        sel = pivot == k
        if not np.any(sel):
            continue
        s = np.sqrt(np.maximum(cand[sel, k], 1e-300)) * 2  # 4 * |component|
        a = m[sel]
        if k == 0:
            q[sel] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s,
                               (a[:, 1, 0] - a[:, 0, 1]) / s, s / 4], -1)
        elif k == 1:
            q[sel] = np.stack([s / 4, (a[:, 0, 1] + a[:, 1, 0]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s,
                               (a[:, 2, 1] - a[:, 1, 2]) / s], -1)
        elif k == 2:
            q[sel] = np.stack([(a[:, 0, 1] + a[:, 1, 0]) / s, s / 4, (a[:, 1, 2] + a[:, 2, 1]) / s,
                               (a[:, 0, 2] - a[:, 2, 0]) / s], -1)
        else:
            q[sel] = np.stack([(a[:, 0, 2] + a[:, 2, 0]) / s, (a[:, 1, 2] + a[:, 2, 1]) / s, s / 4,
                               (a[:, 1, 0] - a[:, 0, 1]) / s], -1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def euler_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw -> (..., 3, 3), R = Rz(yaw) Ry(pitch) Rx(roll) (URDF convention)."""
    rpy = np.asarray(rpy, dtype=np.float64)
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.stack(
        [
            cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr,
        ],
        axis=-1,
    )
    return R.reshape(rpy.shape[:-1] + (3, 3))


def matrix_to_euler(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) roll, pitch, yaw; the inverse of `euler_to_matrix`, pitch in [-pi/2, pi/2].

    The same decomposition as `perception.geometry.matrix_to_euler` (torch), which the tests hold
    it to: pitch from atan2(-R20, hypot(R21, R22)), which keeps float64 round trips exact up to
    the gimbal lock (asin loses half the digits near +-pi/2); at the lock roll is set to 0 and
    yaw read from the second column.
    """
    R = np.asarray(R, dtype=np.float64)
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    cp = np.sqrt(r21 * r21 + r22 * r22)
    pitch = np.arctan2(-r20, cp)
    locked = cp < GIMBAL_EPS
    roll = np.where(locked, 0.0, np.arctan2(r21, r22))
    yaw = np.where(locked, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


def axis_angle_to_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: (..., 3) unit-or-not axis, (...) angle in radians -> (..., 3, 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)[..., None, None]
    x, y, z = np.moveaxis(axis, -1, 0)
    zero = np.zeros_like(x)
    K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(axis.shape[:-1] + (3, 3))
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees between (..., 3, 3) rotations."""
    R_rel = np.einsum("...ji,...jk->...ik", np.asarray(R_a), np.asarray(R_b))
    cos = np.clip((np.einsum("...ii->...", R_rel) - 1) / 2, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def joint_transform(joint_type: str, axis: np.ndarray, origin: np.ndarray, state: float) -> np.ndarray:
    """Motion of a child part about a joint line, expressed in the frame axis and origin live in.

    Revolute: rotation by `state` radians about the line through `origin` along `axis`.
    Prismatic: translation by `state` metres along `axis` (origin unused).
    Returns a (4, 4) transform `T` such that child points move as p' = T p.
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    if joint_type == "revolute":
        R = axis_angle_to_matrix(axis, state)
        origin = np.asarray(origin, dtype=np.float64)
        return make_transform(R, origin - R @ origin)
    if joint_type == "prismatic":
        return make_transform(np.eye(3), axis * state)
    raise ValueError(f"joint_type must be 'revolute' or 'prismatic'. Got {joint_type!r}.")


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """T_world_cam of an OpenCV camera at `eye` looking at `target` (z forward, y down)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along `up`: any perpendicular x will do
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=-1), eye)
