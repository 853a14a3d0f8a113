"""The set abstractions' last layers and their max over neighbours, fused, for the training pass.

A set abstraction ends in a max over each centroid's k neighbours, on activations of tens of MB
at batch 128 (SA1: (128, 128, 16, 64)). As separate tensor operations, the training step spent
most of its time outside the matrix products moving those activations: the max's backward (the
tied-maximum mask, its count, the share), BatchNorm's forward and backward, the ReLU's backward,
and the dense (G, K, C) gradients fed to two more products each (docs/speed.md, "Training").
Each neighbourhood's max sends its gradient to the one row holding it (shared among ties), so
that gradient is sparse: 1 row in K per channel. The ops here use that:

- `two_layer_max_pool` (SA1: Linear, ReLU, Linear, max, on offsets that take no gradient): the
  backward forms each neighbourhood's hidden gradient in a small block through the pooled rows
  alone, masks it by the ReLU and takes both layers' weight gradients from it there.
- `linear_batch_norm_max_pool` (SA2 and the global level: Linear, training-mode BatchNorm, max):
  BatchNorm is the affine map scale x + shift once its statistics are known, so the pooled value
  is scale max(x) + shift where scale >= 0 and scale min(x) + shift where not; the forward is
  one pass over the Linear's output. BatchNorm's gradient is the sparse part plus a part linear
  in x, which goes through the Linear as small (D, D) products and the Gram matrix h^T h.
- `max_pool`: `amax` whose backward shares each gradient among tied maxima, in one pass; what
  the others fall back to.

Tied maxima share a gradient evenly, as `amax`'s backward does. Values and gradients equal the
unfused operations' up to float rounding (BatchNorm's statistics are summed in float64; a tie is
a tie of x rather than of scale x + shift). The kernels release the GIL and split the
neighbourhoods over torch's thread count on Python threads (`thread_pools.py`); they take
C-contiguous float32 or float64 CPU tensors and up to 32 neighbours, and anything else runs as
the unfused tensor operations.
"""
from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch import Tensor, nn

from perception.thread_pools import per_thread, run_split


@njit(cache=True, nogil=True)
def _tied_share_backward(x, pooled, grad, gx, lo, hi):  # pragma: no cover - compiled
    """gx[g, k, c] = grad[g, c] / ties[g, c] where x[g, k, c] == pooled[g, c], else 0, for g in [lo, hi)."""
    K, C = x.shape[1], x.shape[2]
    share = np.empty(C, x.dtype)
    for g in range(lo, hi):
        share[:] = 0
        for k in range(K):
            for c in range(C):
                share[c] += x[g, k, c] == pooled[g, c]
        for c in range(C):
            share[c] = grad[g, c] / share[c]
        for k in range(K):
            for c in range(C):
                gx[g, k, c] = share[c] if x[g, k, c] == pooled[g, c] else 0


@njit(cache=True, nogil=True, error_model="numpy")
def _stats_extremes_ties(x, top, bottom, top_ties, bottom_ties, total, squares, lo, hi):  # pragma: no cover - compiled
    """For g in [lo, hi): top/bottom[g] = max/min of x[g] over k and top/bottom_ties[g] the bit
    sets (int32, K <= 32) of the k that hold them; total/squares += the float64 sums of x and
    x^2 over those rows, per channel."""
    K, C = x.shape[1], x.shape[2]
    for g in range(lo, hi):
        t, b = top[g], bottom[g]
        t[:] = x[g, 0]
        b[:] = x[g, 0]
        for k in range(1, K):
            xk = x[g, k]
            for c in range(C):
                t[c] = max(t[c], xk[c])
                b[c] = min(b[c], xk[c])
        tt, bt = top_ties[g], bottom_ties[g]
        tt[:] = 0
        bt[:] = 0
        for k in range(K):
            xk = x[g, k]
            for c in range(C):
                v = xk[c]
                tt[c] |= np.int32(v == t[c]) << k
                bt[c] |= np.int32(v == b[c]) << k
                total[c] += np.float64(v)
                squares[c] += np.float64(v) * np.float64(v)


@njit(cache=True, nogil=True, error_model="numpy")
def _max_and_ties(y, top, ties, lo, hi):  # pragma: no cover - compiled
    """For g in [lo, hi) and each channel c: top[g, c] = max over k of y[g, k, c], and ties[g, c]
    the bit set (int32, K <= 32) of the k where y[g, k, c] equals it."""
    K, C = y.shape[1], y.shape[2]
    for g in range(lo, hi):
        t = top[g]
        t[:] = y[g, 0]
        for k in range(1, K):
            yk = y[g, k]
            for c in range(C):
                t[c] = max(t[c], yk[c])
        bits = ties[g]
        bits[:] = 0
        for k in range(K):
            yk = y[g, k]
            for c in range(C):
                bits[c] |= np.int32(yk[c] == t[c]) << k


@njit(cache=True, nogil=True)
def _popcount(v):  # pragma: no cover - compiled
    """Set bits of the low 32 bits of v (branch-free, so a loop over channels stays in vector lanes)."""
    v = np.int64(v) & 0xFFFFFFFF
    v = v - ((v >> 1) & 0x55555555)
    v = (v & 0x33333333) + ((v >> 2) & 0x33333333)
    v = (v + (v >> 4)) & 0x0F0F0F0F
    return ((v * 0x01010101) >> 24) & 0xFF


# fastmath: the weight gradients' sums over neighbourhoods may be reassociated (vector lanes).
@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _scatter_pooled(bits, num, hg, w, block, gw, share, first):  # pragma: no cover - compiled
    """One neighbourhood's backward through its pooled entries, for z[c] = max over k of hg[k] . w[c]:
    for every channel c and each row k that holds its maximum (bits[c]), block[k] += s w[c] and
    gw[c] += s hg[k], with s = num[c] / (number of such rows). share, first: (C,) scratch."""
    K, D = hg.shape
    C = w.shape[0]
    tied = 0
    for c in range(C):
        n = _popcount(bits[c])
        share[c] = num[c] / n
        low = np.int64(bits[c]) & 0xFFFFFFFF
        # The lowest such row (none only for a NaN maximum: kept inside the block).
        first[c] = min(_popcount((low & -low) - 1), K - 1)
        tied |= n > 1
    for c in range(C):
        k = first[c]
        s = share[c]
        for d in range(D):
            block[k, d] += s * w[c, d]
    for c in range(C):
        k = first[c]
        s = share[c]
        for d in range(D):
            gw[c, d] += s * hg[k, d]
    if tied:  # the other tied rows
        for c in range(C):
            rest = bits[c] & ~(np.int32(1) << first[c])
            if rest:
                s = share[c]
                for j in range(K):
                    if (rest >> j) & 1:
                        for d in range(D):
                            block[j, d] += s * w[c, d]
                            gw[c, d] += s * hg[j, d]


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _two_layer_pooled_backward(x, h, w2, ties, gz, gw1t, gb1, gw2, lo, hi):  # pragma: no cover - compiled
    """The weight gradients of z[g, c] = max over k of h[g, k] . w2[c], h = relu(x w1^T + b1), for
    g in [lo, hi), added to gw1t (I, D: w1's, transposed), gb1 (D,) and gw2 (C, D): each
    neighbourhood's gradient of h formed in a (K, D) block through its pooled entries alone
    (`_scatter_pooled`), masked by the ReLU and taken into the first layer's weights there, so
    no (G, K, .) gradient is ever written."""
    K, D = h.shape[1], h.shape[2]
    C, I = w2.shape[0], x.shape[2]
    share = np.empty(C, gz.dtype)
    first = np.empty(C, np.int32)
    block = np.empty((K, D), gz.dtype)
    for g in range(lo, hi):
        block[:] = 0
        _scatter_pooled(ties[g], gz[g], h[g], w2, block, gw2, share, first)
        for k in range(K):
            for d in range(D):
                block[k, d] = block[k, d] if h[g, k, d] > 0 else 0  # the ReLU's backward
                gb1[d] += block[k, d]
        for k in range(K):
            for i in range(I):
                xi = x[g, k, i]
                for d in range(D):
                    gw1t[i, d] += block[k, d] * xi


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _sparse_pooled_backward(h, w, ties, num, gh, gw, lo, hi):  # pragma: no cover - compiled
    """`_scatter_pooled` for each neighbourhood g in [lo, hi): adds into gh[g] (G, K, D) and gw (C, D)."""
    C = w.shape[0]
    share = np.empty(C, num.dtype)
    first = np.empty(C, np.int32)
    for g in range(lo, hi):
        _scatter_pooled(ties[g], num[g], h[g], w, gh[g], gw, share, first)


def _compiled(*tensors: Tensor) -> bool:
    return all(t.device.type == "cpu" and t.dtype in (torch.float32, torch.float64) and t.is_contiguous()
               for t in tensors) and len({t.dtype for t in tensors}) == 1


def _as_groups(x: Tensor, dim: int) -> tuple[Tensor, tuple[int, ...]]:
    """x (..., K, ..., C) pooled over `dim` -> a (G, K, rest) view and the pooled shape."""
    dim = dim % x.dim()
    G = int(np.prod(x.shape[:dim], dtype=np.int64))
    return x.reshape(G, x.shape[dim], -1), x.shape[:dim] + x.shape[dim + 1:]


class _MaxPool(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, dim: int) -> Tensor:  # type: ignore[override]
        out = x.amax(dim)
        ctx.save_for_backward(x, out)
        ctx.dim = dim
        return out

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None]:  # type: ignore[override]
        x, out = ctx.saved_tensors
        grad = grad.contiguous()
        if _compiled(x, out, grad):
            groups, _ = _as_groups(x, ctx.dim)
            gx = torch.empty_like(groups)
            run_split(_tied_share_backward, groups.detach().numpy(), out.detach().reshape(groups.shape[0], -1).numpy(),
                 grad.reshape(groups.shape[0], -1).numpy(), gx.numpy())
            return gx.view(x.shape), None
        at_max = torch.eq(x, out.unsqueeze(ctx.dim), out=torch.empty_like(x))
        return at_max.mul_(grad.unsqueeze(ctx.dim) / at_max.sum(ctx.dim, keepdim=True)), None


def max_pool(x: Tensor, dim: int) -> Tensor:
    """Max over `dim`, the same values whichever way; with gradients, each tied maximum gets an
    equal share (ties are common: a cloud with fewer points than the encoder takes repeats some,
    and a neighbourhood holding both copies has equal rows). `max(dim)` would compute indices in
    the forward pass (11x slower than `amax` at (128, 128, 16, 64)) and send a tie's whole
    gradient to one entry."""
    if torch.is_grad_enabled() and x.requires_grad:
        return _MaxPool.apply(x, dim)
    return x.amax(dim=dim)


class _TwoLayerMaxPool(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, w1: Tensor, b1: Tensor, w2: Tensor) -> Tensor:  # type: ignore[override]
        G, K, I = x.shape
        h = torch.addmm(b1.detach(), x.view(G * K, I), w1.detach().t()).relu_().view(G, K, -1)
        y = torch.mm(h.view(G * K, -1), w2.detach().t()).view(G, K, -1)
        top = torch.empty(G, y.shape[-1], dtype=x.dtype)
        ties = torch.empty(G, y.shape[-1], dtype=torch.int32)
        run_split(_max_and_ties, y.numpy(), top.numpy(), ties.numpy())
        ctx.save_for_backward(x, h, w1, w2, ties)
        return top

    @staticmethod
    def backward(ctx, gz: Tensor) -> tuple[None, Tensor, Tensor, Tensor]:  # type: ignore[override]
        x, h, w1, w2, ties = ctx.saved_tensors
        w1_out, w1_in = w1.shape
        gw1t, gb1, gw2 = per_thread(_two_layer_pooled_backward, (x.numpy(), h.numpy(), w2.detach().contiguous().numpy(),
                                     ties.numpy(), gz.contiguous().numpy()), (w1_in, w1_out), (w1_out,), tuple(w2.shape),
                                     dtype=h.numpy().dtype, n=x.shape[0])
        return None, torch.from_numpy(np.ascontiguousarray(gw1t.T)), torch.from_numpy(gb1), torch.from_numpy(gw2)


def two_layer_max_pool(x: Tensor, first: nn.Linear, second: nn.Linear, dim: int) -> Tensor:
    """`max_pool(second(relu(first(x))) - second.bias, dim)`, for an input that takes no gradient
    (SA1's neighbour offsets), whose backward is one pass over the first layer's output: the
    gradient of each neighbourhood's hidden rows formed through the pooled entries alone, masked
    by the ReLU and taken into both layers' weight gradients in place, so neither layer's
    (G, K, C) gradient is ever formed. `second`'s bias is left to the caller (after the max).

    Args:
        x: (..., K, ..., I) channel-last input, no gradient; dim: the neighbour dimension (K <= 32).
        first: Linear(I, D) with bias; second: Linear(D, C).
    Returns:
        x's shape without `dim`, with C channels last.
    """
    groups, pooled_shape = _as_groups(x, dim)
    ok = (_compiled(groups, first.weight, first.bias, second.weight) and not x.requires_grad
          and groups.shape[1] <= 32 and groups.shape[-1] == first.in_features)
    if not ok:
        hidden = torch.relu(first(x))
        return max_pool(torch.matmul(hidden, second.weight.t()), dim)
    return _TwoLayerMaxPool.apply(groups, first.weight, first.bias, second.weight).view(
        pooled_shape[:-1] + (second.out_features,))


def fusable(bn: nn.Module) -> bool:
    """Whether the fused ops compute what `bn` would: a BatchNorm1d in training mode (batch
    statistics), affine, keeping running statistics with a momentum."""
    return (isinstance(bn, nn.BatchNorm1d) and bn.training and bn.affine and bn.track_running_stats
            and bn.momentum is not None and bn.running_mean is not None)


def batch_statistics(total: np.ndarray, squares: np.ndarray, n: int, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """Per-channel mean and biased variance from float64 sums of x and x^2 over n rows."""
    mean = total / n
    var = np.maximum(squares / n - mean * mean, 0.0)
    return torch.from_numpy(mean).to(dtype), torch.from_numpy(var).to(dtype)


def update_running_stats(bn: nn.BatchNorm1d, mean: Tensor, var: Tensor, n: int) -> None:
    """What `nn.BatchNorm1d` does to its buffers after a training batch of n rows with these
    statistics (the running variance takes the unbiased one)."""
    # In place through `.data`, as BatchNorm's own kernel writes them: without a version bump, so
    # a graph built earlier that saved the buffers (an unfused BatchNorm's) can still run backward.
    bn.num_batches_tracked.data.add_(1)
    bn.running_mean.data.mul_(1 - bn.momentum).add_(mean, alpha=bn.momentum)
    bn.running_var.data.mul_(1 - bn.momentum).add_(var * (n / max(n - 1, 1)), alpha=bn.momentum)


class _LinearBatchNormMaxPool(torch.autograd.Function):
    """z = max over k of BN(h w^T) with batch statistics; see `linear_batch_norm_max_pool`."""

    @staticmethod
    def forward(ctx, h: Tensor, w: Tensor, gamma: Tensor, beta: Tensor, eps: float) -> tuple[Tensor, Tensor, Tensor]:  # type: ignore[override]
        G, K, D = h.shape
        C = w.shape[0]
        x = torch.mm(h.detach().view(G * K, D), w.detach().t()).view(G, K, C)
        top, bottom = torch.empty(G, C, dtype=h.dtype), torch.empty(G, C, dtype=h.dtype)
        top_ties, bottom_ties = torch.empty(G, C, dtype=torch.int32), torch.empty(G, C, dtype=torch.int32)
        total, squares = per_thread(_stats_extremes_ties, (x.numpy(), top.numpy(), bottom.numpy(), top_ties.numpy(),
                                     bottom_ties.numpy()), (C,), (C,), dtype=np.float64, n=G)
        mean, var = batch_statistics(total, squares, G * K, h.dtype)
        invstd = torch.rsqrt(var + eps)
        scale = gamma.detach() * invstd  # BatchNorm as the affine map scale x + shift
        up = scale >= 0  # the max of scale x + shift is at x's max where scale >= 0, else at its min
        pooled, ties = torch.where(up, top, bottom), torch.where(up, top_ties, bottom_ties)
        z = (pooled - mean) * scale + beta.detach()
        ctx.save_for_backward(h, w, gamma, pooled, ties, mean, invstd)
        ctx.mark_non_differentiable(mean, var)
        return z, mean, var

    @staticmethod
    def backward(ctx, gz: Tensor, _gm: Tensor, _gv: Tensor):  # type: ignore[override]
        h, w, gamma, pooled, ties, mean, invstd = ctx.saved_tensors
        G, K, D = h.shape
        n = G * K
        h, w, gz = h.detach(), w.detach().contiguous(), gz.contiguous()
        grad_beta = gz.sum(0)
        grad_gamma = (gz * (pooled - mean) * invstd).sum(0)
        scale = gamma.detach() * invstd
        # BatchNorm's backward, dx = scale (g - mean(g)) + slope (x - mean), with g the pooled
        # gradient (scattered to the tied rows) and slope = -scale invstd^2 mean(g (x - mean)):
        slope = -scale * invstd * grad_gamma / n
        offset = -scale * grad_beta / n
        # Its dense part through x = h w^T, without forming dx: dh = h (w^T diag(slope) w) + const,
        # dw = diag(slope) (w h^T h - mean sum(h)) + offset sum(h).
        rows = h.view(n, D)
        gh = torch.addmm(((offset - slope * mean) @ w).expand(n, D), rows, w.t() @ (slope[:, None] * w)).view(G, K, D)
        gram, h_sum = rows.t() @ rows, rows.sum(0)
        gw_dense = slope[:, None] * (w @ gram - mean[:, None] * h_sum) + offset[:, None] * h_sum
        # The pooled part, scale g at the tied rows, added in place.
        (gw_sparse,) = per_thread(_sparse_pooled_backward, (h.numpy(), w.numpy(), ties.numpy(),
                                   (scale * gz).numpy(), gh.numpy()), tuple(w.shape), dtype=h.numpy().dtype, n=G)
        return gh, gw_dense + torch.from_numpy(gw_sparse), grad_gamma, grad_beta, None


def linear_batch_norm_max_pool(h: Tensor, linear: nn.Linear, bn: nn.BatchNorm1d, dim: int) -> Tensor:
    """`max_pool(bn(linear(h) rows), dim)` in training mode, fused: `bn` normalizes with the batch
    statistics over every row and updates its running statistics as `nn.BatchNorm1d` does.

    BatchNorm is the affine map scale x + shift once its statistics are known, so the pooled
    output is scale max(x) + shift where scale >= 0 and scale min(x) + shift where it is not: the
    forward is one pass over x = linear(h) (statistics, maxima, minima and their rows together)
    and never writes the normalized activations. In the backward, BatchNorm's gradient is a
    sparse part (the pooled gradient at the rows holding each extreme) plus a part linear in x,
    which goes through the Linear as products with two (D, D) and (C, D) matrices and the Gram
    matrix h^T h: no (G, K, C) gradient is formed, and the sparse part touches 1/K of the rows.

    Args:
        h: (..., K, ..., D) channel-last input of `linear`; dim: the neighbour dimension (K <= 32).
        linear: Linear(D, C) without bias; bn: a `fusable` BatchNorm1d over C channels.
    Returns:
        h's shape without `dim`, with C channels last.
    """
    groups, pooled_shape = _as_groups(h, dim)
    ok = (_compiled(groups, linear.weight, bn.weight, bn.bias) and fusable(bn) and linear.bias is None
          and groups.shape[1] <= 32 and groups.shape[-1] == linear.in_features and linear.out_features == bn.num_features)
    if not ok:
        return max_pool(bn(linear(h.reshape(-1, h.shape[-1]))).view(h.shape[:-1] + (-1,)), dim)
    z, mean, var = _LinearBatchNormMaxPool.apply(groups, linear.weight, bn.weight, bn.bias, bn.eps)
    update_running_stats(bn, mean, var, groups.shape[0] * groups.shape[1])
    return z.view(pooled_shape[:-1] + (linear.out_features,))
