"""Pool several pose hypotheses of one cloud into one pose: the medoid, then the mean of its inliers.

Flow6D is a sampler: the DFM chain starts from random bins and jumps at random, and the CFM
starts from a draw of the anchor-probs mixture, so two runs on the same cloud give two poses.
Running H chains side by side (one batch) and pooling them removes most of that sampling
spread (NOTES.md, "Several hypotheses per cloud"). The pooling is robust to a minority mode (a
yaw flip, a wrong translation bin): the medoid is the hypothesis nearest all others, and only
hypotheses within a tolerance of it enter the mean.

Pure batched torch functions; float64 in, float64 out.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from perception.geometry import canonical_symmetric_rotation, rotation_error


@dataclass
class PooledPose:
    """Output of `pool_hypotheses` for B clouds with H hypotheses each.

    Attributes:
        R: (B, 3, 3) pooled rotation; t: (B, 3) pooled translation.
        medoid: (B,) index of the medoid hypothesis.
        inliers: (B, H) bool, the hypotheses that entered the mean (the medoid always does).
    """

    R: Tensor
    t: Tensor
    medoid: Tensor
    inliers: Tensor


def hypothesis_distances(R: Tensor, t: Tensor, symmetry: Tensor | int, rot_scale: float, trans_scale: float) -> Tensor:
    """Pairwise distances between hypotheses: rotation / rot_scale + translation / trans_scale.

    Args:
        R: (B, H, 3, 3), t: (B, H, 3).
        symmetry: the object's symmetry order about its z axis, scalar or (B,) (see
            `geometry.rotation_error`: 0 continuous, n-fold, 1 none).
        rot_scale: radians counted as one unit; trans_scale: metres counted as one unit.
    Returns:
        (B, H, H) symmetric, zero on the diagonal.
    """
    B, H = R.shape[:2]
    Ra = R.unsqueeze(2).expand(B, H, H, 3, 3)
    Rb = R.unsqueeze(1).expand(B, H, H, 3, 3)
    sym = torch.as_tensor(symmetry, device=R.device)
    sym = sym.view(-1, 1, 1).expand(B, H, H) if sym.dim() else sym
    d_rot = rotation_error(Ra, Rb, sym)
    d_trans = (t.unsqueeze(2) - t.unsqueeze(1)).norm(dim=-1)
    return d_rot / rot_scale + d_trans / trans_scale


def chordal_mean(R: Tensor, weights: Tensor) -> Tensor:
    """Weighted chordal L2 mean of rotations: the projection of sum_h w_h R_h onto SO(3).

    Args:
        R: (B, H, 3, 3); weights: (B, H) non-negative, at least one positive per row.
    Returns:
        (B, 3, 3) proper rotations.
    """
    M = (R * weights.to(R).unsqueeze(-1).unsqueeze(-1)).sum(1)
    U, _, Vh = torch.linalg.svd(M)
    d = torch.det(U @ Vh)
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return U @ D @ Vh


def pool_hypotheses(R: Tensor, t: Tensor, symmetry: Tensor | int, rot_tol: float, trans_tol: float) -> PooledPose:
    """Medoid of H hypotheses, then the mean of those within tolerance of it.

    Distances count a rotation of `rot_tol` radians and a translation of `trans_tol` metres as
    one unit each; a hypothesis is an inlier when its rotation is within `rot_tol` *and* its
    translation within `trans_tol` of the medoid's. Before averaging, each inlier's rotation is
    replaced by the member of its symmetry family nearest the medoid (for a can, the spin about
    its axis is arbitrary and must not be averaged).

    Args:
        R: (B, H, 3, 3), t: (B, H, 3) hypotheses.
        symmetry: symmetry order, scalar or (B,) (0 continuous, n-fold, 1 none).
        rot_tol: radians; trans_tol: metres.
    Returns:
        `PooledPose`; with H = 1 it returns the single hypothesis unchanged.
    """
    if R.dim() != 4 or R.shape[-2:] != (3, 3) or t.shape != R.shape[:2] + (3,):
        raise ValueError(f"expected R (B, H, 3, 3) and t (B, H, 3). Got {tuple(R.shape)} and {tuple(t.shape)}.")
    if not (rot_tol > 0 and trans_tol > 0):
        raise ValueError(f"tolerances must be positive. Got rot_tol={rot_tol}, trans_tol={trans_tol}.")
    B, H = R.shape[:2]
    ar = torch.arange(B, device=R.device)
    if H == 1:
        return PooledPose(R[:, 0], t[:, 0], torch.zeros(B, dtype=torch.long, device=R.device),
                          torch.ones(B, 1, dtype=torch.bool, device=R.device))
    D = hypothesis_distances(R, t, symmetry, rot_tol, trans_tol)
    medoid = D.sum(-1).argmin(-1)
    R_m, t_m = R[ar, medoid], t[ar, medoid]
    sym = torch.as_tensor(symmetry, device=R.device)
    if bool((sym == 1).all()):
        R_aligned = R  # no symmetry: every family has one member, the rotation itself
    else:
        sym_bh = sym.view(-1, 1).expand(B, H) if sym.dim() else sym.expand(B, H)
        R_aligned = canonical_symmetric_rotation(R, R_m[:, :, 0].unsqueeze(1).expand(B, H, 3), sym_bh,
                                                 up=R_m[:, :, 2].unsqueeze(1).expand(B, H, 3))
    d_rot = rotation_error(R_aligned, R_m.unsqueeze(1).expand(B, H, 3, 3), 1)
    d_trans = (t - t_m.unsqueeze(1)).norm(dim=-1)
    inliers = (d_rot <= rot_tol) & (d_trans <= trans_tol)
    inliers[ar, medoid] = True
    w = inliers.to(R.dtype)
    t_mean = (t * w.unsqueeze(-1)).sum(1) / w.sum(1, keepdim=True)
    return PooledPose(chordal_mean(R_aligned, w), t_mean, medoid, inliers)
