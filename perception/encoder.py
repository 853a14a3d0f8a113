"""PointNet++ set abstraction (single-scale grouping) on precomputed grouping indices.

No sampling or neighbour search happens here: `processor.compute_grouping` supplies FPS centroid
and kNN indices once per cloud, so the network is a few gathers and channel-last matmuls, which
is what a CPU runs fast. The same indices encode the observed cloud (stage 1) and the
canonicalized cloud (stage 2), since a rigid motion preserves both FPS order and neighbourhoods.
"""
from __future__ import annotations

import threading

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
        if not self.training and not torch.is_grad_enabled():
            # Inference: each BatchNorm folded into its Linear (one pass over the activations
            # instead of two; BatchNorm1d on (rows, C) was 18 % of the encoder's CPU time at
            # batch 96). Equal to the layer-by-layer path up to float32 rounding.
            for weight, bias in self.folded():
                x = torch.relu_(torch.nn.functional.linear(x, weight, bias))
            return x.reshape(shape + (self.out_dim,))
        for layer in self.layers:
            x = layer(x)
        return x.reshape(shape + (self.out_dim,))

    def folded(self) -> list[tuple[Tensor, Tensor | None]]:
        """(weight, bias) per layer with eval-mode BatchNorm folded in (running statistics)."""
        out: list[tuple[Tensor, Tensor | None]] = []
        layers = list(self.layers)
        i = 0
        while i < len(layers):
            lin = layers[i]
            assert isinstance(lin, nn.Linear)
            if i + 1 < len(layers) and isinstance(layers[i + 1], nn.BatchNorm1d):
                bn = layers[i + 1]
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                bias = bn.bias - bn.running_mean * scale
                if lin.bias is not None:
                    bias = bias + lin.bias * scale
                out.append((lin.weight * scale.unsqueeze(1), bias))
                i += 3
            else:
                out.append((lin.weight, lin.bias))
                i += 2
        return out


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
        if not self.training and not torch.is_grad_enabled():
            return self._infer(points, idx1, nbr1, idx2, nbr2)
        p = points * self.cfg.point_scale
        c1 = gather(p, idx1)  # (B, S1, 3)
        local1 = gather(p, nbr1) - c1.unsqueeze(2)  # (B, S1, k1, 3)
        f1 = max_pool(self.sa1(local1), 2)  # (B, S1, C1)
        c2 = gather(c1, idx2)  # (B, S2, 3)
        local2 = gather(c1, nbr2) - c2.unsqueeze(2)  # (B, S2, k2, 3)
        f2 = max_pool(self.sa2(torch.cat([local2, gather(f1, nbr2)], dim=-1)), 2)  # (B, S2, C2)
        return max_pool(self.glob(torch.cat([c2, f2], dim=-1)), 1)  # (B, Cg)

    def _infer(self, points: Tensor, idx1: Tensor, nbr1: Tensor, idx2: Tensor, nbr2: Tensor) -> Tensor:
        """`forward` without gradients, the same operations writing into reused buffers.

        At batch 96 the set-abstraction activations are tens of MB per layer; allocated fresh
        every call, the kernel faults their pages in again each time, which cost about as much
        as the matrix products (docs/speed.md). The buffers live per thread and are kept at the
        size of the largest batch (`release_workspace` frees them); the returned features are freshly allocated.
        """
        ws = _workspace()
        B, N = points.shape[:2]
        S1, k1 = nbr1.shape[1:]
        S2, k2 = nbr2.shape[1:]
        p = (points * self.cfg.point_scale).reshape(B * N, 3)
        c1 = _gather_into(ws, "c1", p, idx1, N)  # (B S1, 3)
        local1 = _gather_into(ws, "local1", p, nbr1, N).view(B, S1, k1, 3)
        local1 -= c1.view(B, S1, 1, 3)
        f1 = _mlp_into(ws, "sa1", self.sa1, local1.view(B * S1 * k1, 3))
        f1 = torch.amax(f1.view(B, S1, k1, -1), dim=2, out=ws.get("f1", (B, S1, f1.shape[-1]), f1)).view(B * S1, -1)
        c2 = _gather_into(ws, "c2", c1, idx2, S1)  # (B S2, 3)
        x2 = ws.get("x2", (B, S2, k2, 3 + f1.shape[-1]), f1)
        # Both gathers read the same neighbour rows: one flat index serves them.
        flat2 = _flat_index(nbr2, S1)
        l2 = torch.index_select(c1, 0, flat2, out=ws.get("l2", (B * S2 * k2, 3), c1)).view(B, S2, k2, 3)
        torch.sub(l2, c2.view(B, S2, 1, 3), out=x2[..., :3])
        x2[..., 3:] = torch.index_select(f1, 0, flat2, out=ws.get("g2", (B * S2 * k2, f1.shape[-1]), f1)).view(B, S2, k2, -1)
        f2 = _mlp_into(ws, "sa2", self.sa2, x2.view(B * S2 * k2, -1))
        f2 = torch.amax(f2.view(B, S2, k2, -1), dim=2, out=ws.get("f2", (B, S2, f2.shape[-1]), f2))
        x3 = torch.cat([c2.view(B, S2, 3), f2], dim=-1, out=ws.get("x3", (B, S2, 3 + f2.shape[-1]), f2))
        g = _mlp_into(ws, "glob", self.glob, x3.view(B * S2, -1))
        return g.view(B, S2, -1).amax(dim=1)


class _Workspace:
    """Named flat buffers that grow to the largest size asked for; `get` returns a view of the
    front of one. One per thread, shared by every encoder (calls in a thread run one at a time)."""

    def __init__(self) -> None:
        self.buffers: dict[tuple[str, torch.dtype, torch.device, bool], Tensor] = {}

    def get(self, name: str, shape: tuple[int, ...], like: Tensor) -> Tensor:
        # Buffers made under torch.inference_mode are inference tensors, which may not be written
        # outside it (e.g. under no_grad): each mode keeps its own.
        key = (name, like.dtype, like.device, torch.is_inference_mode_enabled())
        n = 1
        for d in shape:
            n *= int(d)
        buf = self.buffers.get(key)
        if buf is None or buf.numel() < n:
            buf = self.buffers[key] = torch.empty(n, dtype=like.dtype, device=like.device)
        return buf[:n].view(shape)


_WORKSPACES = threading.local()


def _workspace() -> _Workspace:
    ws = getattr(_WORKSPACES, "ws", None)
    if ws is None:
        ws = _WORKSPACES.ws = _Workspace()
    return ws


def release_workspace() -> None:
    """Free this thread's inference buffers (they are kept at the largest batch seen)."""
    _WORKSPACES.ws = None


def _flat_index(idx: Tensor, n: int) -> Tensor:
    """(B, ...) indices into n rows per batch item -> flat indices into (B n) rows."""
    B = idx.shape[0]
    offset = (torch.arange(B, device=idx.device) * n).view((B,) + (1,) * (idx.dim() - 1))
    return (idx + offset).reshape(-1)


def _gather_into(ws: _Workspace, name: str, x: Tensor, idx: Tensor, n: int) -> Tensor:
    """Rows of x (B n, C) at idx (B, ...) into the buffer `name`: (B prod(...), C)."""
    flat = _flat_index(idx, n)
    return torch.index_select(x, 0, flat, out=ws.get(name, (flat.numel(), x.shape[-1]), x))


def _mlp_into(ws: _Workspace, name: str, mlp_: "PointMLP", x: Tensor) -> Tensor:
    """`PointMLP` inference (BatchNorm folded) on (rows, C), each layer written into its buffer."""
    for i, (weight, bias) in enumerate(mlp_.folded()):
        out = ws.get(f"{name}.{i}", (x.shape[0], weight.shape[0]), x)
        if bias is None:
            torch.mm(x, weight.t(), out=out)
        else:
            torch.addmm(bias, x, weight.t(), out=out)
        x = out.relu_()
    return x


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
