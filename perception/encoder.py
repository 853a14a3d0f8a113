"""PointNet++ set abstraction (single-scale grouping) on precomputed grouping indices.

No sampling or neighbour search happens here: `processor.compute_grouping` supplies FPS centroid
and kNN indices once per cloud, so the network is a few gathers and channel-last matmuls, which
is what a CPU runs fast. The same indices encode the observed cloud (stage 1) and the
canonicalized cloud (stage 2), since a rigid motion preserves both FPS order and neighbourhoods.
"""
from __future__ import annotations

import threading
from typing import Callable, Iterable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.config import EncoderConfig
from perception.max_pool import fusable, linear_batch_norm_max_pool, max_pool, two_layer_max_pool
from perception.weight_cache import weight_cached


def gather(x: Tensor, idx: Tensor) -> Tensor:
    """x (B, N, C), idx (B, ...) long -> (B, ..., C): row idx[b, ...] of x[b].

    One `index_select` over the flattened rows: the same values as `x[b, idx]`, and a backward
    that adds each gradient row into place (`index_add_`), where advanced indexing's backward
    (`index_put_` with accumulation) took five times as long at SA2's training shapes
    (docs/speed.md, "Training")."""
    B, N = x.shape[:2]
    return x.reshape(B * N, *x.shape[2:]).index_select(0, _flat_index(idx, N)).view(*idx.shape, *x.shape[2:])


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

    def pooled(self, x: Tensor, dim: int, from_layer: int = 0) -> Tensor:
        """`max_pool(self(x), dim)` for training, with the last layer's bias and ReLU after the max.

        A per-channel constant and a monotonic map commute with a max over one channel's rows
        (float rounding is monotonic too), so the values and the gradients are those of the
        MLP followed by the max; but the bias, the ReLU and the ReLU's backward run on the pooled
        tensor, k times smaller than the (B, S, k, C) activations, whose memory traffic is most
        of a training step (docs/speed.md, "Training"). Each Linear runs as `x @ W.T`, whose
        backward forms the weight gradient as `x.T @ grad` (W.T contiguous): for the 3-channel
        first layer 3x faster than `F.linear`'s `grad.T @ x`. Where `max_pool.py` covers them,
        the last layers run fused with the max, their backward through the pooled rows alone: a
        two-layer MLP without BatchNorm on an input without gradient (SA1), or a last Linear and
        its training-mode BatchNorm (SA2, the global level).

        Args:
            x: (..., C_in) channel-last input of `layers[from_layer]` (from_layer > 0: the caller
                ran the layers before it, e.g. the encoder's split first product for SA2).
            dim: the dimension of x (not the last) to pool over.
        Returns:
            x's shape without `dim`, with out_dim channels last.
        """
        shape = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        layers = list(self.layers)
        kinds = [type(layer) for layer in layers[from_layer:]]
        if kinds == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU] and layers[from_layer].bias is not None:
            # Both layers and the max in one op, the backward in one pass (max_pool.py; SA1).
            first, second = layers[from_layer], layers[from_layer + 2]
            pooled = two_layer_max_pool(x.view(shape + (x.shape[-1],)), first, second, dim)
            return torch.relu(pooled if second.bias is None else pooled + second.bias)
        for i in range(from_layer, len(layers) - 1):
            layer = layers[i]
            if i == len(layers) - 3 and isinstance(layer, nn.Linear) and fusable(layers[i + 1]):
                # The last Linear, its BatchNorm and the max in one op (max_pool.py); the ReLU after the max.
                return torch.relu(linear_batch_norm_max_pool(x.view(shape + (x.shape[-1],)), layer, layers[i + 1], dim))
            if isinstance(layer, nn.Linear):
                # A contiguous W.T: autograd forms the gradient of a transposed view as grad.T @ x.
                w_t = layer.weight.t().contiguous()
                x = torch.mm(x, w_t) if layer.bias is None else torch.addmm(layer.bias, x, w_t)
            else:
                x = layer(x)
        # No fused kernel covers these layers (e.g. a BatchNorm in eval mode).
        return torch.relu(max_pool(x.reshape(shape + (x.shape[-1],)), dim))

    def folded(self) -> list[tuple[Tensor, Tensor | None]]:
        """(weight, bias) per layer with eval-mode BatchNorm folded in (running statistics); kept
        until a weight or a running statistic changes."""
        # Each layer's own parameters and buffers (read directly: `parameters()` costs more than the key).
        tensors = [t for layer in self.layers for t in (*layer._parameters.values(), *layer._buffers.values()) if t is not None]
        return weight_cached(self, "_folded_cache", tensors, self._fold)

    def _fold(self) -> list[tuple[Tensor, Tensor | None]]:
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
        f1 = self.sa1.pooled(local1, 2)  # (B, S1, C1)
        c2 = gather(c1, idx2)  # (B, S2, 3)
        local2 = gather(c1, nbr2) - c2.unsqueeze(2)  # (B, S2, k2, 3)
        f2 = self.sa2.pooled(self._sa2_first_product(local2, f1, nbr2), 2, from_layer=1)  # (B, S2, C2)
        return self.glob.pooled(torch.cat([c2, f2], dim=-1), 1)  # (B, Cg)

    def _sa2_first_product(self, local2: Tensor, f1: Tensor, nbr2: Tensor) -> Tensor:
        """The SA2 MLP's first Linear on [local2, f1 gathered at nbr2], the feature part applied
        to the S1 centroids before the gather: a Linear commutes with gathering rows, and there
        are k2 * S2 / S1 (here 4) times fewer centroids than gathered rows.

        Args:
            local2: (B, S2, k2, 3) neighbour offsets; f1: (B, S1, C1) SA1 features; nbr2: (B, S2, k2).
        Returns:
            (B, S2, k2, C) the layer's output before its BatchNorm (or with its bias, without one).
        """
        first = self.sa2.layers[0]
        assert isinstance(first, nn.Linear)
        w_offset, w_feature = first.weight[:, :3], first.weight[:, 3:]
        B, S2, k2, _ = local2.shape
        per_centroid = torch.mm(f1.reshape(-1, f1.shape[-1]), w_feature.t().contiguous()).view(B, f1.shape[1], -1)
        z = torch.mm(local2.reshape(-1, 3), w_offset.t().contiguous()).view(B, S2, k2, -1) + gather(per_centroid, nbr2)
        return z if first.bias is None else z + first.bias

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
        f1 = _pooled_into(ws, "sa1", self.sa1, local1.view(B * S1 * k1, 3), (B, S1, k1)).view(B * S1, -1)
        c2 = _gather_into(ws, "c2", c1, idx2, S1)  # (B S2, 3)
        x2 = ws.get("x2", (B, S2, k2, 3 + f1.shape[-1]), f1)
        # Both gathers read the same neighbour rows: one flat index serves them.
        flat2 = _flat_index(nbr2, S1)
        l2 = torch.index_select(c1, 0, flat2, out=ws.get("l2", (B * S2 * k2, 3), c1)).view(B, S2, k2, 3)
        torch.sub(l2, c2.view(B, S2, 1, 3), out=x2[..., :3])
        x2[..., 3:] = torch.index_select(f1, 0, flat2, out=ws.get("g2", (B * S2 * k2, f1.shape[-1]), f1)).view(B, S2, k2, -1)
        f2 = _pooled_into(ws, "sa2", self.sa2, x2.view(B * S2 * k2, -1), (B, S2, k2))
        x3 = torch.cat([c2.view(B, S2, 3), f2], dim=-1, out=ws.get("x3", (B, S2, 3 + f2.shape[-1]), f2))
        return _pooled_into(ws, "glob", self.glob, x3.view(B * S2, -1), (B, S2), fresh=True)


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


def _pooled_into(ws: _Workspace, name: str, mlp_: "PointMLP", x: Tensor, rows: tuple[int, ...],
                 fresh: bool = False) -> Tensor:
    """`PointMLP` inference (BatchNorm folded) on x (prod(rows), C) and the max over the last of
    `rows`, each layer written into its buffer; the last layer's bias and ReLU after the max, as
    in `PointMLP.pooled`. Returns rows[:-1] + (out_dim,), in a buffer unless `fresh`."""
    layers = mlp_.folded()
    for i, (weight, bias) in enumerate(layers):
        out = ws.get(f"{name}.{i}", (x.shape[0], weight.shape[0]), x)
        if i == len(layers) - 1:
            torch.mm(x, weight.t(), out=out)
            pooled_shape = rows[:-1] + (weight.shape[0],)
            x = out.view(rows + (weight.shape[0],))
            pooled = torch.amax(x, dim=-2) if fresh else torch.amax(x, dim=-2, out=ws.get(f"{name}.pool", pooled_shape, x))
            if bias is not None:
                pooled += bias
            return pooled.relu_()
        if bias is None:
            torch.mm(x, weight.t(), out=out)
        else:
            torch.addmm(bias, x, weight.t(), out=out)
        x = out.relu_()
    raise ValueError(f"the {name} MLP has no layers.")


def mlp(in_dim: int, hidden: int, out_dim: int, num_layers: int) -> nn.Sequential:
    """Head MLP: (num_layers - 1) hidden Linear -> LayerNorm -> SiLU blocks, then a Linear."""
    layers: list[nn.Module] = []
    d = in_dim
    for _ in range(num_layers - 1):
        layers += [nn.Linear(d, hidden), nn.LayerNorm(hidden), nn.SiLU()]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def plain_forward(layers: Iterable[nn.Module]) -> Callable[[Tensor], Tensor]:
    """The forward of `layers` in order (Linear, LayerNorm and SiLU modules, as `mlp` builds them) as direct
    functional calls: the same kernels on the same weights (read at call time, so a loaded state
    dict counts), without `nn.Module.__call__`'s per-module dispatch, which the sampler pays 20
    times an estimate (tests/perception/test_speed.py holds it equal to the module's forward).
    A list of a Sequential's modules (`list(net)[1:]`) costs less to make than a slice of it
    (`net[1:]` builds a new Sequential, about 0.04 ms)."""
    ops: list[Callable[[Tensor], Tensor]] = []
    for layer in layers:
        if isinstance(layer, nn.Linear):
            ops.append(lambda h, m=layer: F.linear(h, m.weight, m.bias))
        elif isinstance(layer, nn.LayerNorm):
            ops.append(lambda h, m=layer: F.layer_norm(h, m.normalized_shape, m.weight, m.bias, m.eps))
        elif isinstance(layer, nn.SiLU):
            ops.append(F.silu)
        else:
            raise TypeError(f"plain_forward: no functional form for {type(layer).__name__}")

    def forward(h: Tensor) -> Tensor:
        for op in ops:
            h = op(h)
        return h
    return forward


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
