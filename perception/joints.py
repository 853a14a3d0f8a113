"""Articulated categories: the kinematic tree, joint motions, the joint head and its losses.

Joint-centric child poses (the paper's "Articulated objects Extension"): the root part's pose comes
from the two-stage pipeline; for every joint a head on the root-canonicalized cloud's features
predicts the axis u, a point q on the axis and the state s in the root part's frame, together with
each child part's rest-state box centre c in that frame. A child's pose then follows from the tree
that `sim.categories` declares (parent, child, type), composed from the root down:

    M_child = M_parent @ J(u, q, s),       T_root_child = M_child @ Trans(c),

J = rotation by s about the line (q, u) (revolute) or translation by s u (prismatic), exactly as
`sim.categories.kinematics.part_motions` moves an instance. Lines (u, q) are rest-state lines in
the root frame; for a joint hanging from the root (every category here) that is the current line.
Points are column vectors; T_a_b maps frame b to frame a. Torch here is batched (B, ...); the
numpy `joint_targets` turns a dataset sample into the head's training targets.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.config import JointConfig
from perception.encoder import mlp
from sim.categories import get_category
from sim.geometry import invert_transform, joint_transform

# Target keys `joint_targets` adds to a prepared sample (root-part frame, metres / radians).
TARGET_KEYS: tuple[str, ...] = ("joint_axis_root", "joint_origin_root", "joint_state", "rest_center_root", "T_root_part")


@dataclass(frozen=True)
class KinematicTree:
    """A category's kinematic tree as `sim.categories` declares it.

    Attributes:
        parents, children: (J,) part indices of each joint (part 0 is the root).
        types: (J,) "revolute" | "prismatic".
        ranges: (J,) upper - lower state limit (radians or metres), the state loss's unit.
        order: joint indices such that a joint's parent part is placed before the joint is applied.
    """

    category: str
    num_parts: int
    parents: tuple[int, ...]
    children: tuple[int, ...]
    types: tuple[str, ...]
    ranges: tuple[float, ...]
    order: tuple[int, ...]

    @classmethod
    def from_category(cls, name: str) -> "KinematicTree":
        spec = get_category(name)
        order: list[int] = []
        placed, pending = {0}, list(range(spec.num_joints))
        while pending:
            ready = [j for j in pending if spec.joints[j].parent in placed]
            if not ready:
                raise ValueError(f"{name}: joints {pending} do not hang from the root part.")
            for j in ready:
                order.append(j)
                placed.add(spec.joints[j].child)
                pending.remove(j)
        return cls(name, spec.num_parts, tuple(j.parent for j in spec.joints), tuple(j.child for j in spec.joints),
                   tuple(j.type for j in spec.joints), tuple(float(j.upper - j.lower) for j in spec.joints), tuple(order))

    @property
    def num_joints(self) -> int:
        return len(self.types)

    @property
    def revolute(self) -> tuple[bool, ...]:
        return tuple(t == "revolute" for t in self.types)

    @property
    def state_units(self) -> tuple[str, ...]:
        return tuple("rad" if r else "m" for r in self.revolute)


# -- torch kinematics -------------------------------------------------------------------------------

def rodrigues(u: Tensor, angle: Tensor) -> Tensor:
    """(..., 3) unit axes, (...) angles (radians) -> (..., 3, 3) rotations about the axes."""
    x, y, z = u.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(u.shape[:-1] + (3, 3))
    a = angle[..., None, None]
    eye = torch.eye(3, dtype=u.dtype, device=u.device).expand(K.shape)
    return eye + torch.sin(a) * K + (1 - torch.cos(a)) * (K @ K)


def homogeneous(R: Tensor, t: Tensor) -> Tensor:
    """(..., 3, 3), (..., 3) -> (..., 4, 4)."""
    T = torch.zeros(R.shape[:-2] + (4, 4), dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def joint_motions(tree: KinematicTree, u: Tensor, q: Tensor, s: Tensor) -> Tensor:
    """Motion of each joint's child about its rest line: (B, J, 3) unit axes, (B, J, 3) points, (B, J) -> (B, J, 4, 4).

    Revolute: p' = R (p - q) + q with R = rot(u, s); prismatic: p' = p + s u (q unused).
    """
    rev = torch.tensor(tree.revolute, device=u.device).view(1, -1, 1, 1)
    R_rev = rodrigues(u, s)
    R = torch.where(rev, R_rev, torch.eye(3, dtype=u.dtype, device=u.device).expand_as(R_rev))
    t_rev = q - (R_rev @ q.unsqueeze(-1)).squeeze(-1)
    t = torch.where(rev[..., 0], t_rev, u * s.unsqueeze(-1))
    return homogeneous(R, t)


def compose(tree: KinematicTree, u: Tensor, q: Tensor, s: Tensor, rest: Tensor) -> Tensor:
    """Every part's pose in the root part's frame: T_root_part (B, P, 4, 4).

    Args:
        u, q: (B, J, 3) rest-state joint lines in the root frame (unit axes, points on them).
        s: (B, J) joint states.
        rest: (B, P, 3) each part's rest-state box centre in the root frame (row 0 is zero).
    """
    local = joint_motions(tree, u, q, s)
    B = u.shape[0]
    eye = torch.eye(4, dtype=u.dtype, device=u.device).expand(B, 4, 4)
    motions: list[Tensor | None] = [eye] + [None] * (tree.num_parts - 1)
    for j in tree.order:
        motions[tree.children[j]] = motions[tree.parents[j]] @ local[:, j]  # type: ignore[operator]
    M = torch.stack([m if m is not None else eye for m in motions], 1)
    return M @ homogeneous(torch.eye(3, dtype=u.dtype, device=u.device).expand(rest.shape[:-1] + (3, 3)), rest)


def box_corners(extents: Tensor) -> Tensor:
    """(..., 3) full side lengths -> (..., 8, 3) corners of the centred box."""
    signs = torch.tensor([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=extents.dtype,
                         device=extents.device)
    return 0.5 * extents.unsqueeze(-2) * signs


# -- numpy targets ----------------------------------------------------------------------------------

def joint_targets(tree: KinematicTree, sample: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The joint head's targets for one dataset sample, in the root part's frame.

    The dataset gives each joint's current line (axis, a point on it) and state in the camera frame
    and every part's pose. Walking the tree from the root, each line is taken back to its rest
    position by the inverse of its parent's motion, and each child's rest box centre c follows from
    T_root_child = M_child Trans(c).

    Returns:
        joint_axis_root (J, 3) unit, joint_origin_root (J, 3) the foot of the perpendicular from
        the root origin onto the line, joint_state (J,), rest_center_root (P, 3) (row 0 zero),
        T_root_part (P, 4, 4).
    """
    T_cam_part = np.asarray(sample["T_cam_part"], dtype=np.float64)
    axes = np.asarray(sample["joint_axis"], dtype=np.float64).reshape(-1, 3)
    origins = np.asarray(sample["joint_origin"], dtype=np.float64).reshape(-1, 3)
    states = np.asarray(sample["joint_state"], dtype=np.float64).reshape(-1)
    J, P = tree.num_joints, tree.num_parts
    if T_cam_part.shape[0] != P or axes.shape[0] != J or states.shape[0] != J:
        raise ValueError(f"a {tree.category} sample needs {P} part poses and {J} joints. "
                         f"Got {T_cam_part.shape[0]} parts, {axes.shape[0]} joint axes, {states.shape[0]} joint states.")
    T_root_cam = invert_transform(T_cam_part[0])
    T_root_part = T_root_cam @ T_cam_part
    u_cur = axes @ T_root_cam[:3, :3].T
    q_cur = origins @ T_root_cam[:3, :3].T + T_root_cam[:3, 3]
    motions = [np.eye(4)] + [np.eye(4)] * (P - 1)
    u_rest, q_rest, rest = np.zeros((J, 3)), np.zeros((J, 3)), np.zeros((P, 3))
    for j in tree.order:
        M_p_inv = invert_transform(motions[tree.parents[j]])
        u = M_p_inv[:3, :3] @ u_cur[j]
        u /= np.linalg.norm(u)
        q = M_p_inv[:3, :3] @ q_cur[j] + M_p_inv[:3, 3]
        motions[tree.children[j]] = motions[tree.parents[j]] @ joint_transform(tree.types[j], u, q, states[j])
        rest[tree.children[j]] = (invert_transform(motions[tree.children[j]]) @ T_root_part[tree.children[j]])[:3, 3]
        u_rest[j], q_rest[j] = u, q - (q @ u) * u
    return {"joint_axis_root": u_rest, "joint_origin_root": q_rest, "joint_state": states,
            "rest_center_root": rest, "T_root_part": T_root_part}


# -- the head and its loss --------------------------------------------------------------------------

@dataclass
class JointOutput:
    """Joint head output in the root part's frame (batch-first).

    Attributes:
        axis: (B, J, 3) unit; origin: (B, J, 3) metres; state: (B, J); rest: (B, P, 3) (row 0 zero).
    """

    axis: Tensor
    origin: Tensor
    state: Tensor
    rest: Tensor


class JointHead(nn.Module):
    """Features of the root-canonicalized cloud (B, F) -> `JointOutput`.

    Outputs are residuals around priors measured on the training data (`set_priors`): the mean
    axis, the mean foot point, the mean state, the mean rest centres. They are buffers, so the
    checkpoint carries them; the last layer starts at zero, so an untrained head predicts them.
    The network works in scaled units: decimetres (x point_scale) for points, the joint's range
    for states.
    """

    def __init__(self, feature_dim: int, tree: KinematicTree, cfg: JointConfig, point_scale: float):
        super().__init__()
        self.tree, self.point_scale = tree, point_scale
        J, P = tree.num_joints, tree.num_parts
        self.net = mlp(feature_dim, cfg.hidden, 7 * J + 3 * (P - 1), cfg.num_layers)
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)
        self.register_buffer("axis_prior", torch.tensor([[1.0, 0.0, 0.0]] * J))
        self.register_buffer("origin_prior", torch.zeros(J, 3))
        self.register_buffer("state_prior", torch.zeros(J))
        self.register_buffer("rest_prior", torch.zeros(P, 3))
        self.register_buffer("state_range", torch.tensor(tree.ranges, dtype=torch.float32))

    @torch.no_grad()
    def set_priors(self, targets: Mapping[str, np.ndarray]) -> None:
        """Means over prepared training targets (arrays stacked over samples, see `joint_targets`)."""
        axis = torch.as_tensor(np.asarray(targets["joint_axis_root"]).mean(0), dtype=torch.float32)
        self.axis_prior.copy_(F.normalize(axis, dim=-1))
        self.origin_prior.copy_(torch.as_tensor(np.asarray(targets["joint_origin_root"]).mean(0)))
        self.state_prior.copy_(torch.as_tensor(np.asarray(targets["joint_state"]).mean(0)))
        self.rest_prior.copy_(torch.as_tensor(np.asarray(targets["rest_center_root"]).mean(0)))
        self.rest_prior[0] = 0.0

    def forward(self, feat: Tensor) -> JointOutput:
        B, J, P = feat.shape[0], self.tree.num_joints, self.tree.num_parts
        out = self.net(feat)
        d_axis = out[:, :3 * J].view(B, J, 3)
        d_origin = out[:, 3 * J:6 * J].view(B, J, 3)
        d_state = out[:, 6 * J:7 * J]
        d_rest = out[:, 7 * J:].view(B, P - 1, 3)
        axis = F.normalize(self.axis_prior + d_axis, dim=-1)
        origin = self.origin_prior + d_origin / self.point_scale
        state = self.state_prior + d_state * self.state_range
        rest = torch.cat([torch.zeros(B, 1, 3, dtype=out.dtype, device=out.device),
                          self.rest_prior[1:] + d_rest / self.point_scale], 1)
        return JointOutput(axis, origin, state, rest)

    def compose(self, out: JointOutput) -> Tensor:
        """(B, P, 4, 4) T_root_part from a head output."""
        return compose(self.tree, out.axis, out.origin, out.state, out.rest)


def joint_loss(head: JointHead, out: JointOutput, batch: Mapping[str, Tensor], cfg: JointConfig) -> tuple[Tensor, dict[str, float]]:
    """Geometric joint losses (see `JointConfig` for the terms and their units).

    Args:
        batch: prepared tensors with the `TARGET_KEYS` and `extents` (B, P, 3).
    Returns:
        (scalar loss, info dict: j_axis, j_origin, j_state, j_rest, j_pose, j_axis_deg, j_state_abs).
    """
    ps = head.point_scale
    u_gt = batch["joint_axis_root"].to(out.axis)
    q_gt = batch["joint_origin_root"].to(out.axis)
    s_gt = batch["joint_state"].to(out.axis)
    c_gt = batch["rest_center_root"].to(out.axis)
    T_gt = batch["T_root_part"].to(out.axis)
    cos = (out.axis * u_gt).sum(-1)
    l_axis = (1 - cos).mean()
    d = out.origin - q_gt
    along = (d * u_gt).sum(-1)
    perp = d - along.unsqueeze(-1) * u_gt
    perp_dist = torch.sqrt((perp * perp).sum(-1) + 1e-12) * ps
    l_origin = F.smooth_l1_loss(perp_dist, torch.zeros_like(perp_dist), beta=0.1)
    l_along = F.smooth_l1_loss(along * ps, torch.zeros_like(along), beta=0.1)
    l_state = F.smooth_l1_loss((out.state - s_gt) / head.state_range, torch.zeros_like(s_gt), beta=0.05)
    l_rest = F.smooth_l1_loss(out.rest[:, 1:] * ps, c_gt[:, 1:] * ps, beta=0.1)
    loss = (cfg.axis_weight * l_axis + cfg.origin_weight * l_origin + cfg.origin_along_weight * l_along
            + cfg.state_weight * l_state + cfg.rest_weight * l_rest)
    T_pred = head.compose(out)
    corners = box_corners(batch["extents"][:, 1:].to(out.axis))  # (B, P-1, 8, 3)

    def move(T: Tensor) -> Tensor:
        return corners @ T[:, 1:, :3, :3].transpose(-1, -2) + T[:, 1:, None, :3, 3]

    l_pose = (move(T_pred) - move(T_gt)).norm(dim=-1).mean() * ps
    if cfg.pose_weight > 0:
        loss = loss + cfg.pose_weight * l_pose
    info = {"j_axis": l_axis.item(), "j_origin": l_origin.item(), "j_state": l_state.item(), "j_rest": l_rest.item(),
            "j_pose": l_pose.item(), "j_axis_deg": torch.rad2deg(torch.acos(cos.clamp(-1, 1))).mean().item(),
            "j_state_abs": (out.state - s_gt).abs().mean().item(), "j_loss": loss.item()}
    return loss, info


def place(head: JointHead, out: JointOutput, R_root: Tensor, T_root: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Map a head output from the root frame into the frame the root pose lives in.

    Args:
        R_root, T_root: (B, 3, 3), (B, 3) root part pose (e.g. working frame, estimated).
    Returns:
        R (B, P, 3, 3), t (B, P, 3) every part's pose (row 0 is the root itself); joint axes
        (B, J, 3) and origins (B, J, 3) in that frame; all in R_root's dtype.
    """
    T_root_part = head.compose(out).to(R_root.dtype)
    Rr = R_root.unsqueeze(1)
    R = Rr @ T_root_part[..., :3, :3]
    t = (Rr @ T_root_part[..., :3, 3:]).squeeze(-1) + T_root.unsqueeze(1)
    axis = (Rr @ out.axis.to(R_root.dtype).unsqueeze(-1)).squeeze(-1)
    origin = (Rr @ out.origin.to(R_root.dtype).unsqueeze(-1)).squeeze(-1) + T_root.unsqueeze(1)
    return R, t, axis, origin


def perturb_pose(R: Tensor, T: Tensor, rot_std_deg: float, trans_std: float) -> tuple[Tensor, Tensor]:
    """(B, 3, 3), (B, 3) -> the pose with Gaussian noise on each Euler angle (right-multiplied) and on T."""
    from perception.geometry import euler_to_matrix

    noise = torch.randn(R.shape[0], 3, dtype=R.dtype, device=R.device) * np.radians(rot_std_deg)
    return R @ euler_to_matrix(noise), T + trans_std * torch.randn(T.shape, dtype=T.dtype, device=T.device)
