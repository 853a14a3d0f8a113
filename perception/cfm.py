"""Stage 2: continuous flow matching of the 6-d sub-bin residual (anchor-probs prior, OT path, ODE).

The residual r = (dR, dT) is expressed in the anchor frame, the frame of the canonicalized cloud
P_inv = R_a^T (P - T_a) that the velocity network sees: the object in P_inv sits exactly at pose
(euler(dR), dT), so the network regresses what it observes. Composition:
    R = R_a @ euler_to_matrix(dR),   T = T_a + R_a @ dT,
which is the paper's R = dR' (x) R_a, T = T_a + dT' with the camera-frame residual
dR' = R_a euler(dR) R_a^T, dT' = R_a dT. The state the ODE integrates is r divided by a fixed
scale (one bin width per rotation / translation dimension), so all six entries are O(1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from perception.bins import PoseBins
from perception.dfm import categorical
from perception.encoder import TimeEmbedding, mlp, plain_forward
from perception.geometry import euler_to_matrix, matrix_to_euler
from perception.weight_cache import weight_cached


@dataclass
class OTPath:
    """psi_t(z0) = (1 - (1 - sigma_min) t) z0 + t z1; target velocity z1 - (1 - sigma_min) z0."""

    sigma_min: float = 1e-4

    def sample(self, z0: Tensor, z1: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """z0, z1 (B, D), t (B,) -> (z_t, u_t), both (B, D)."""
        tt = t.unsqueeze(-1)
        z_t = (1 - (1 - self.sigma_min) * tt) * z0 + tt * z1
        return z_t, z1 - (1 - self.sigma_min) * z0

    def velocity_from_endpoint(self, z1_hat: Tensor, z_t: Tensor, t: Tensor) -> Tensor:
        """The path's velocity at z_t if it ends at z1_hat: (z1_hat - (1 - sigma_min) z_t) / (1 - (1 - sigma_min) t).

        (B, D), (B, D), (B,) -> (B, D). Follows from eliminating z0 from z_t and u_t; an Euler step
        from the last grid time t = 1 - h lands on z1_hat up to sigma_min.
        """
        a = 1 - self.sigma_min
        return (z1_hat - a * z_t) / (1 - a * t).unsqueeze(-1)


def cfm_loss(v: Tensor, u: Tensor) -> Tensor:
    """(B, D) predicted and target velocities -> (B,) squared error summed over D."""
    return ((v - u) ** 2).sum(-1)


class EulerODESolver:
    """Fixed-step Euler integration of dz/dt = v(z, t) from t = 0 to 1."""

    def __init__(self, step_size: float = 0.1):
        if not 0 < step_size <= 1:
            raise ValueError(f"step_size must be in (0, 1]. Got {step_size}.")
        self.step_size = step_size

    def grid(self, device: torch.device | None = None, dtype: torch.dtype = torch.float32) -> Tensor:
        """(S + 1,) times from 0 to 1."""
        n = max(1, round(1.0 / self.step_size))
        return torch.linspace(0.0, 1.0, n + 1, device=device, dtype=dtype)

    @torch.no_grad()
    def integrate(self, velocity, z0: Tensor, return_trace: bool = False, start_step: int = 0
                  ) -> tuple[Tensor, Tensor | None]:
        """velocity: callable (z (B, D), t (B,)) -> (B, D); if it also has a method `step(z, i)`
        (e.g. `ConditionedVelocity`), that is called at grid step i instead.

        `start_step`: z0 is the state at grid time `start_step` (tracking starts late, from a
        prior it trusts) rather than at 0. Returns z(1) and, if asked, (S + 1 - start_step, B, D)."""
        grid = self.grid(z0.device, z0.dtype)
        if not 0 <= start_step < len(grid) - 1:
            raise ValueError(f"start_step must be in 0..{len(grid) - 2}. Got {start_step}.")
        step = getattr(velocity, "step", None)
        z = z0
        traj = [z0]
        for i in range(start_step, len(grid) - 1):
            h = grid[i + 1] - grid[i]
            v = step(z, i) if step is not None else velocity(z, grid[i].expand(z.shape[0]))
            z = z + h * v
            if return_trace:
                traj.append(z)
        return z, (torch.stack(traj) if return_trace else None)


class VelocityHead(nn.Module):
    """v(z_t, t | canonical-cloud features): (B, F), (B, D), (B,) -> (B, D)."""

    def __init__(self, feature_dim: int, hidden: int, num_layers: int, time_embedding: int, dim: int = 6):
        super().__init__()
        self.time = TimeEmbedding(time_embedding)
        self.net = mlp(feature_dim + dim + self.time.dim, hidden, dim, num_layers)

    def forward(self, feat: Tensor, z: Tensor, t: Tensor) -> Tensor:
        return self.net(torch.cat([feat, z, self.time(t)], dim=-1))


class ConditionedVelocity:
    """Inference-only velocity field on fixed canonical-cloud features and a fixed time grid.

    The first layer W [feat, z, tau(t)] + b splits into W_f feat + b (once per cloud),
    W_tau tau(t_i) (once per grid step) and W_z z; an endpoint head's output becomes the OT
    path's velocity with the step's denominator 1 - (1 - sigma_min) t_i computed once. Equal to
    `VelocityHead.forward` (+ `OTPath.velocity_from_endpoint`) up to float32 rounding.

    Args:
        head: the velocity network; feat: (B, F); times: (S + 1,) the ODE grid.
        path: the OT path, for endpoint outputs; predict: the config's `cfm.predict`.
    """

    def __init__(self, head: VelocityHead, feat: Tensor, times: Tensor, path: OTPath, predict: str):
        first = head.net[0]
        F_dim = feat.shape[-1]
        W = first.weight
        D = W.shape[1] - F_dim - head.time.dim
        self.base = torch.addmm(first.bias, feat, W[:, :F_dim].t())
        self.W_z = W[:, F_dim:F_dim + D].t()
        self.time_proj = weight_cached(head, "_step_cache", (first.weight,), lambda: head.time(times) @ W[:, F_dim + D:].t(),
                                       (times.device, tuple(times.tolist())))
        self.rest = plain_forward(list(head.net)[1:])
        self.predict = predict
        self.a = 1 - path.sigma_min
        self.denom = 1 - self.a * times  # (S + 1,): the same elementwise products as one per step

    def step(self, z: Tensor, i: int) -> Tensor:
        """z (B, D) at grid step i -> velocity (B, D)."""
        h = torch.addmm(self.base, z, self.W_z)
        h += self.time_proj[i]
        out = self.rest(h)
        if self.predict == "velocity":
            return out
        z1_hat = out + z if self.predict == "endpoint-offset" else out
        return (z1_hat - self.a * z) / self.denom[i]


# -- anchor-probs prior -----------------------------------------------------------------------------

def top_n(probs: Tensor, n: int) -> tuple[Tensor, Tensor]:
    """(B, d, K) -> indices (B, d, n) long and probabilities (B, d, n), most probable first."""
    p, idx = probs.topk(n, dim=-1)
    return idx, p


def sample_mixture(bins: PoseBins, top_idx: Tensor, top_p: Tensor, sigma_bins: float,
                   generator: torch.Generator | None = None) -> Tensor:
    """Draw pose values from the per-dimension Gaussian mixture over the top-N bins.

    p(v^i) = sum_m pi_m^i N(v^i | centre(B_m^i), (sigma_bins * width^i)^2): the component is
    picked by the (renormalized) top-N probabilities, the offset within it is Gaussian.

    Args:
        top_idx, top_p: (B, d, n).
    Returns:
        (B, d) float64 values (angles wrapped for periodic dimensions).
    """
    B, d, n = top_idx.shape
    w = top_p.double() / top_p.double().sum(-1, keepdim=True).clamp_min(1e-12)
    m = categorical(w, generator).unsqueeze(-1)
    chosen = top_idx.gather(-1, m).squeeze(-1)
    centres = bins.centers(chosen)
    width = torch.tensor(bins.width, dtype=torch.float64, device=top_idx.device)
    eps = torch.randn(centres.shape, generator=generator, dtype=torch.float64, device=top_idx.device)
    return bins.diff(centres + sigma_bins * width * eps, torch.zeros_like(centres))


def noise_probs(bins: PoseBins, x1: Tensor, noise_bins: float, generator: torch.Generator | None = None) -> Tensor:
    """A synthetic stage-1 posterior around the truth: (B, d) long -> (B, d, K).

    Each dimension's peak sits at the true bin plus N(0, noise_bins) bins and falls off as a
    Gaussian of the same width (circular distance for periodic dimensions).
    """
    K = bins.num_bins
    centre = x1.double() + noise_bins * torch.randn(x1.shape, generator=generator, dtype=torch.float64, device=x1.device)
    k = torch.arange(K, dtype=torch.float64, device=x1.device)
    dist = k - centre.unsqueeze(-1)
    per = torch.tensor(bins.periodic, device=x1.device).view(1, -1, 1)
    dist = torch.where(per, torch.remainder(dist + K / 2, K) - K / 2, dist)
    return torch.softmax(-0.5 * (dist / noise_bins) ** 2, dim=-1).float()


# -- residual <-> pose ------------------------------------------------------------------------------

@dataclass
class ResidualScale:
    """The residual state is r / scale: one bin width for rotation, `trans_bins` mean bin widths for translation."""

    rot: float
    trans: float

    @classmethod
    def from_bins(cls, bins: PoseBins, trans_bins: float = 1.0) -> "ResidualScale":
        return cls(rot=2 * math.pi / bins.num_bins, trans=trans_bins * sum(bins.width[3:]) / 3)

    def tensor(self, like: Tensor) -> Tensor:
        return torch.tensor([self.rot] * 3 + [self.trans] * 3, dtype=like.dtype, device=like.device)


def pose_to_residual(R_a: Tensor, T_a: Tensor, R: Tensor, T: Tensor, scale: ResidualScale) -> Tensor:
    """Pose (R, T) relative to the anchor (R_a, T_a), in anchor coordinates and scaled: (B, 6)."""
    Rt = R_a.transpose(-1, -2)
    r_rot = matrix_to_euler(Rt @ R)
    r_t = (Rt @ (T - T_a).unsqueeze(-1)).squeeze(-1)
    r = torch.cat([r_rot, r_t], -1)
    return r / scale.tensor(r)


def residual_to_pose(R_a: Tensor, T_a: Tensor, z: Tensor, scale: ResidualScale) -> tuple[Tensor, Tensor]:
    """Inverse of `pose_to_residual`: R = R_a euler(dR), T = T_a + R_a dT."""
    r = z.to(R_a.dtype) * scale.tensor(R_a)
    R = R_a @ euler_to_matrix(r[..., :3])
    T = T_a + (R_a @ r[..., 3:].unsqueeze(-1)).squeeze(-1)
    return R, T
