"""PointNet++ set abstraction (single-scale grouping) on precomputed grouping indices.

No sampling or neighbour search happens here: `processor.compute_grouping` supplies FPS centroid
and kNN indices once per cloud, so the network is a few gathers and channel-last matmuls, which
is what a CPU runs fast. The same indices encode the observed cloud (stage 1) and the
canonicalized cloud (stage 2), since a rigid motion preserves both FPS order and neighbourhoods.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from perception.config import EncoderConfig


def gather(x: Tensor, idx: Tensor) -> Tensor:
    """x (B, N, C), idx (B, ...) long -> (B, ..., C)."""
    B = x.shape[0]
    b = torch.arange(B, device=x.device).view((B,) + (1,) * (idx.dim() - 1))
    return x[b, idx]


class PointMLP(nn.Module):
    """Shared per-point MLP on channel-last input (..., C): Linear -> BatchNorm -> ReLU per layer
    (Linear with bias -> ReLU when `norm` is False)."""

    def __init__(self, in_dim: int, widths: tuple[int, ...], norm: bool = True):
        super().__init__()
        layers: list[nn.Module] = []
        for w in widths:
            if norm:
                layers += [nn.Linear(in_dim, w, bias=False), nn.BatchNorm1d(w), nn.ReLU(inplace=True)]
            else:
                layers += [nn.Linear(in_dim, w), nn.ReLU(inplace=True)]
            in_dim = w
        self.layers = nn.ModuleList(layers)
        self.out_dim = in_dim

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for layer in self.layers:
            x = layer(x)
        return x.reshape(shape + (self.out_dim,))


def max_pool(x: Tensor, dim: int) -> Tensor:
    """Max over `dim`; the same values whichever way, computed the fastest way for the mode.

    Training: `max(dim).values`, whose backward scatters to one index (`amax`'s backward builds
    an equality mask over the whole (B, S, k, C) tensor: 2x slower fwd + bwd at batch 128).
    Inference: `amax`, which skips the indices (5x faster at batch 128, 15x at batch 5, one
    thread; NOTES.md, "Latency").
    """
    if torch.is_grad_enabled() and x.requires_grad:
        return x.max(dim=dim).values
    return x.amax(dim=dim)


class PointNet2Encoder(nn.Module):
    """Two set-abstraction levels and a global one, max-pooled to one feature per cloud."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.sa1 = PointMLP(3, cfg.sa1_mlp, norm=cfg.sa1_norm)
        self.sa2 = PointMLP(3 + self.sa1.out_dim, cfg.sa2_mlp)
        self.glob = PointMLP(3 + self.sa2.out_dim, cfg.global_mlp)
        self.out_dim = self.glob.out_dim

    def forward(self, points: Tensor, idx1: Tensor, nbr1: Tensor, idx2: Tensor, nbr2: Tensor) -> Tensor:
        """Encode clouds.

        Args:
            points: (B, N, 3) centred clouds, metres.
            idx1: (B, S1) long; nbr1: (B, S1, k1) long; idx2: (B, S2) long; nbr2: (B, S2, k2) long.
        Returns:
            (B, out_dim) global features.
        """
        p = points * self.cfg.point_scale
        c1 = gather(p, idx1)  # (B, S1, 3)
        local1 = gather(p, nbr1) - c1.unsqueeze(2)  # (B, S1, k1, 3)
        f1 = max_pool(self.sa1(local1), 2)  # (B, S1, C1)
        c2 = gather(c1, idx2)  # (B, S2, 3)
        local2 = gather(c1, nbr2) - c2.unsqueeze(2)  # (B, S2, k2, 3)
        f2 = max_pool(self.sa2(torch.cat([local2, gather(f1, nbr2)], dim=-1)), 2)  # (B, S2, C2)
        return max_pool(self.glob(torch.cat([c2, f2], dim=-1)), 1)  # (B, Cg)


def mlp(in_dim: int, hidden: int, out_dim: int, num_layers: int) -> nn.Sequential:
    """Head MLP: (num_layers - 1) hidden Linear -> LayerNorm -> SiLU blocks, then a Linear."""
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(num_layers - 1):
        layers += [nn.Linear(d, hidden), nn.LayerNorm(hidden), nn.SiLU()]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class TimeEmbedding(nn.Module):
    """t in [0, 1] (B,) -> (B, dim) sinusoidal features (fixed frequencies)."""

    def __init__(self, dim: int):
        super().__init__()
        half = max(dim // 2, 1)
        self.register_buffer("freqs", torch.exp(torch.linspace(0.0, 6.0, half)) * torch.pi, persistent=False)
        self.dim = 2 * half

    def forward(self, t: Tensor) -> Tensor:
        x = t.unsqueeze(-1) * self.freqs
        return torch.cat([torch.sin(x), torch.cos(x)], dim=-1)
