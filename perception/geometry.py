"""Pure, batched rotation maths in torch for the estimator (any float dtype, any device).

Conventions match `sim/geometry.py`:
- Euler angles are (roll, pitch, yaw) about the fixed x, y, z axes: R = Rz(yaw) @ Ry(pitch) @ Rx(roll).
  `matrix_to_euler` returns pitch in [-pi/2, pi/2] and roll, yaw in (-pi, pi].
- The 6-D rotation representation is the first two columns of R (Zhou et al. 2019), stored as
  (..., 6) = (col0, col1).
- Rotations act on column vectors: p_a = R_a_b @ p_b.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from sim.geometry import GIMBAL_EPS  # one lock threshold for the numpy and torch decompositions


def euler_to_matrix(rpy: Tensor) -> Tensor:
    """(..., 3) roll, pitch, yaw in radians -> (..., 3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, cp, cy = torch.cos(rpy[..., 0]), torch.cos(rpy[..., 1]), torch.cos(rpy[..., 2])
    sr, sp, sy = torch.sin(rpy[..., 0]), torch.sin(rpy[..., 1]), torch.sin(rpy[..., 2])
    rows = [
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    ]
    return torch.stack(rows, dim=-1).reshape(rpy.shape[:-1] + (3, 3))


def matrix_to_euler(R: Tensor) -> Tensor:
    """(..., 3, 3) rotation -> (..., 3) roll, pitch, yaw; the inverse of `euler_to_matrix`.

    Pitch comes from atan2(-R20, hypot(R21, R22)) rather than asin(-R20): asin loses half the
    digits near +-pi/2, atan2 keeps float64 round trips at ~1e-15 up to the lock itself. At the
    lock only yaw - roll (pitch = +pi/2) or yaw + roll (pitch = -pi/2) is defined; roll is set to 0.
    """
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    cp = torch.sqrt(r21 * r21 + r22 * r22)
    pitch = torch.atan2(-r20, cp)
    locked = cp < GIMBAL_EPS
    zero = torch.zeros_like(pitch)
    roll = torch.where(locked, zero, torch.atan2(r21, r22))
    yaw_free = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    # roll = 0 at the lock: R = Rz(yaw) Ry(+-pi/2), whose first column is zero in x, y; read yaw
    # from the second column instead: R01 = -sin(yaw), R11 = cos(yaw).
    yaw_locked = torch.atan2(-R[..., 0, 1], R[..., 1, 1])
    yaw = torch.where(locked, yaw_locked, yaw_free)
    return torch.stack([roll, pitch, yaw], dim=-1)


def wrap_angle(x: Tensor) -> Tensor:
    """Wrap angles to [-pi, pi)."""
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def rot6d_to_matrix(d6: Tensor) -> Tensor:
    """(..., 6) two raw columns -> (..., 3, 3) via Gram-Schmidt; any non-degenerate input is valid."""
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(R: Tensor) -> Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rotz(angle: Tensor) -> Tensor:
    """(...) angle -> (..., 3, 3) rotation about z."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(angle.shape + (3, 3))


def geodesic_angle(R_a: Tensor, R_b: Tensor) -> Tensor:
    """(..., 3, 3) x2 -> (...) angle of R_a^T R_b in radians (plain, no symmetry)."""
    R_rel = R_a.transpose(-1, -2) @ R_b
    cos = (R_rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    # acos is ill-conditioned near 0; atan2 of (sin, cos) keeps small angles accurate.
    skew = torch.stack(
        [R_rel[..., 2, 1] - R_rel[..., 1, 2], R_rel[..., 0, 2] - R_rel[..., 2, 0], R_rel[..., 1, 0] - R_rel[..., 0, 1]], -1
    )
    sin = skew.norm(dim=-1) / 2
    return torch.atan2(sin, cos)


def up_axis_angle(R_a: Tensor, R_b: Tensor) -> Tensor:
    """(..., 3, 3) x2 -> (...) angle in radians between the z (up) columns: the error of a pose of
    an object symmetric about its z axis, blind to any rotation about that axis."""
    za, zb = R_a[..., :, 2], R_b[..., :, 2]
    cross = torch.cross(za, zb, dim=-1).norm(dim=-1)
    dot = (za * zb).sum(-1)
    return torch.atan2(cross, dot)


# A symmetry travels as one int code: the order about the object's z axis (0 continuous, n >= 1
# n-fold, 1 none), plus FLIP when the object also looks the same turned upside down (a half turn
# about its x axis: a can, a plain box). Upright, the flip never shows; lying down it decides
# which end is which.
FLIP = 256


def symmetry_code(order: int, flip: bool = False) -> int:
    """The int code of a symmetry: `order` about z, plus FLIP when upside down looks the same."""
    return int(order) + (FLIP if flip else 0)


def _symmetry_tensor(symmetry: Tensor | int | bool, shape: torch.Size, device: torch.device) -> Tensor:
    """Symmetry orders (codes without the flip) as an int64 tensor of `shape`; a bool means
    continuous (True) or none (False)."""
    sym = torch.as_tensor(symmetry, device=device)
    if sym.dtype == torch.bool:
        sym = torch.where(sym, 0, 1)
    return torch.remainder(sym.long(), FLIP).expand(shape)


def _flip_tensor(symmetry: Tensor | int | bool, shape: torch.Size, device: torch.device) -> Tensor:
    """Whether each symmetry code carries FLIP, as a bool tensor of `shape`."""
    sym = torch.as_tensor(symmetry, device=device)
    if sym.dtype == torch.bool:
        return torch.zeros(shape, dtype=torch.bool, device=device)
    return (sym.long() >= FLIP).expand(shape)


def rotx_pi(like: Tensor) -> Tensor:
    """(3, 3) half turn about x, in `like`'s dtype and device."""
    return torch.diag(torch.tensor([1.0, -1.0, -1.0])).to(like)


def _spin_error(R_pred: Tensor, R_gt: Tensor, order: Tensor) -> Tensor:
    err = geodesic_angle(R_pred, R_gt)
    max_order = int(order.max()) if order.numel() else 1
    for k in range(1, max_order):
        angle = 2 * math.pi * k / order.clamp(min=1).to(R_gt.dtype)
        alt = geodesic_angle(R_pred, R_gt @ rotz(angle))
        err = torch.where(k < order, torch.minimum(err, alt), err)
    continuous = order == 0
    return torch.where(continuous, up_axis_angle(R_pred, R_gt), err) if bool(continuous.any()) else err


def rotation_error(R_pred: Tensor, R_gt: Tensor, symmetry: Tensor | int | bool) -> Tensor:
    """Symmetry-aware rotation error in radians.

    Args:
        R_pred, R_gt: (..., 3, 3).
        symmetry: symmetry code (`symmetry_code`), scalar or (...). Its order about z: 0
            continuous (the up-axis angle), n >= 1 n-fold (the smallest geodesic angle to any
            R_gt Rz(2 pi k / n); 1 is plain geodesic); with FLIP, the smaller of the errors to
            R_gt and to R_gt turned upside down. A bool means continuous (True) or none (False).
    """
    shape = R_pred.shape[:-2]
    order = _symmetry_tensor(symmetry, shape, R_pred.device)
    err = _spin_error(R_pred, R_gt, order)
    flip = _flip_tensor(symmetry, shape, R_pred.device)
    if bool(flip.any()):
        err = torch.where(flip, torch.minimum(err, _spin_error(R_pred, R_gt @ rotx_pi(R_gt), order)), err)
    return err


def canonical_symmetric_rotation(R: Tensor, reference: Tensor, symmetry: Tensor | int | bool = 0,
                                 up: Tensor | None = None) -> Tensor:
    """Pick the member of R's symmetry family whose x axis leans most toward `reference`.

    For an object symmetric about its z axis every R Rz(theta) explains the cloud equally well
    (for an n-fold symmetric one, every R Rz(2 pi k / n)); fixing the member by a direction of
    the observation frame makes the training target a function of the cloud. Where the object
    z axis is parallel to `reference` the choice falls back to the frame's y axis. With FLIP in
    the code and `up` given, the upside-down member is taken first wherever its z axis leans
    more toward `up`.

    Args:
        R: (..., 3, 3) object rotations in the observation frame.
        reference: (3,) or (..., 3) direction in the observation frame.
        symmetry: code, scalar or (...): order 0 continuous, n >= 1 n-fold (1 leaves the spin),
            plus FLIP.
        up: (3,) or (..., 3) direction that the chosen member's z axis leans toward (flip only).
    Returns:
        (..., 3, 3) canonical rotations (the same z axis as R, up to the flip).
    """
    if up is not None:
        flip = _flip_tensor(symmetry, R.shape[:-2], R.device)
        down = (R[..., :, 2] * up.to(R).expand(R.shape[:-2] + (3,))).sum(-1) < 0
        R = torch.where((flip & down).unsqueeze(-1).unsqueeze(-1), R @ rotx_pi(R), R)
    ref = reference.to(R).expand(R.shape[:-2] + (3,))
    a = (R.transpose(-1, -2) @ ref.unsqueeze(-1)).squeeze(-1)  # reference in object coordinates
    fallback = (R.transpose(-1, -2) @ torch.tensor([0.0, 1.0, 0.0]).to(R).expand_as(ref).unsqueeze(-1)).squeeze(-1)
    degenerate = a[..., :2].norm(dim=-1, keepdim=True) < 1e-6
    a = torch.where(degenerate, fallback, a)
    theta = torch.atan2(a[..., 1], a[..., 0])
    order = _symmetry_tensor(symmetry, R.shape[:-2], R.device)
    step = 2 * math.pi / order.clamp(min=1).to(R.dtype)
    theta = torch.where(order == 0, theta, torch.round(theta / step) * step)
    return torch.where((order == 1).unsqueeze(-1).unsqueeze(-1), R, R @ rotz(theta))
