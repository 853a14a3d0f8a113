import pytest
import torch
from torch import nn

from perception.max_pool import fusable, linear_batch_norm_max_pool, max_pool, two_layer_max_pool


def _tied(shape: tuple[int, ...], dtype: torch.dtype, seed: int) -> torch.Tensor:
    """Random activations (G, K, C) whose neighbourhoods hold repeated rows, as padded clouds do."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(*shape, dtype=dtype, generator=g)
    x[:, 3] = x[:, 1]  # rows 1 and 3 tie everywhere
    x[0, 0, 0] = x[0, 2, 0] = 10.0  # a tied clear maximum
    x[1, 0, 1] = x[1, 2, 1] = -10.0  # a tied clear minimum
    return x


def _reference_linear_bn_pool(h: torch.Tensor, linear: nn.Linear, bn: nn.BatchNorm1d) -> torch.Tensor:
    G, K, _ = h.shape
    return bn(linear(h.reshape(G * K, -1))).view(G, K, -1).amax(1)


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-15), (torch.float32, 1e-6)])
@pytest.mark.parametrize("threads", [1, 2])
def test_max_pool_backward_shares_each_gradient_among_the_tied_maxima_like_amax(dtype, tol, threads):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        x = _tied((6, 5, 4), dtype, 0).reshape(2, 3, 5, 4).requires_grad_(True)
        g = torch.randn(2, 3, 4, dtype=dtype)
        (ours,) = torch.autograd.grad((max_pool(x, 2) * g).sum(), x)
        (ref,) = torch.autograd.grad((x.amax(2) * g).sum(), x)
    finally:
        torch.set_num_threads(before)
    torch.testing.assert_close(ours, ref, rtol=0, atol=tol)
    torch.testing.assert_close(ours[0, 0, 0, 0], g[0, 0, 0] / 2)  # the tied maximum, halved
    assert torch.count_nonzero(ours) < ours.numel() / 2


def test_max_pool_takes_the_tensor_path_off_the_compiled_one_with_the_same_gradient():
    x = _tied((6, 5, 4), torch.float64, 1).transpose(0, 2).requires_grad_(True)  # not contiguous
    g = torch.randn(4, 6, dtype=torch.float64)
    (ours,) = torch.autograd.grad((max_pool(x, 1) * g).sum(), x)
    (ref,) = torch.autograd.grad((x.amax(1) * g).sum(), x)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-15)


def _bn(C: int, dtype: torch.dtype, seed: int) -> nn.BatchNorm1d:
    g = torch.Generator().manual_seed(seed)
    bn = nn.BatchNorm1d(C).to(dtype).train()
    with torch.no_grad():
        bn.weight.copy_(torch.randn(C, dtype=dtype, generator=g))  # negative scales: the max is a min
        bn.weight[0] = -abs(bn.weight[0])
        bn.bias.copy_(torch.randn(C, dtype=dtype, generator=g))
        bn.running_mean.copy_(torch.randn(C, dtype=dtype, generator=g))
        bn.running_var.copy_(torch.rand(C, dtype=dtype, generator=g) + 0.5)
    return bn


def _linear(D: int, C: int, dtype: torch.dtype, seed: int) -> nn.Linear:
    torch.manual_seed(seed)
    return nn.Linear(D, C, bias=False).to(dtype)


@pytest.mark.parametrize("K", [5, 32])  # 32: a tie in row 31, the int32 bit set's sign bit
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-10), (torch.float32, 2e-4)])
@pytest.mark.parametrize("threads", [1, 2])
def test_fused_linear_batch_norm_and_max_equal_the_layers_then_amax(K, dtype, tol, threads):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        G, D, C = 9, 4, 6
        h = _tied((G, K, D), dtype, 2).abs().requires_grad_(True)  # ReLU outputs: the mean is off 0
        with torch.no_grad():
            h[:, K - 1] = h[:, 1]
        ours_lin, ref_lin = _linear(D, C, dtype, 8), _linear(D, C, dtype, 8)
        ours_bn, ref_bn = _bn(C, dtype, 3), _bn(C, dtype, 3)
        assert fusable(ours_bn)
        out, ref = linear_batch_norm_max_pool(h, ours_lin, ours_bn, 1), _reference_linear_bn_pool(h, ref_lin, ref_bn)
        assert out.shape == ref.shape == (G, C)
        torch.testing.assert_close(out, ref, rtol=tol, atol=tol)
        w = torch.randn(G, C, dtype=dtype)
        params = lambda lin, bn: [h, lin.weight, bn.weight, bn.bias]  # noqa: E731
        for a, b in zip(torch.autograd.grad((out * w).sum(), params(ours_lin, ours_bn)),
                        torch.autograd.grad((ref * w).sum(), params(ref_lin, ref_bn))):
            torch.testing.assert_close(a, b, rtol=tol, atol=tol)
    finally:
        torch.set_num_threads(before)
    for name in ("running_mean", "running_var"):
        torch.testing.assert_close(getattr(ours_bn, name), getattr(ref_bn, name), rtol=tol, atol=tol)
    assert ours_bn.num_batches_tracked.item() == ref_bn.num_batches_tracked.item() == 1


def test_the_minimum_is_pooled_where_the_batch_norm_scale_is_negative():
    h = _tied((4, 5, 3), torch.float64, 4)
    linear = _linear(3, 3, torch.float64, 9)
    bn = _bn(3, torch.float64, 5)
    with torch.no_grad():
        bn.weight.copy_(torch.tensor([-1.0, 2.0, 0.0], dtype=torch.float64))
        x = linear(h)
    out = linear_batch_norm_max_pool(h, linear, bn, 1)
    mean, std = x.reshape(-1, 3).mean(0), (x.reshape(-1, 3).var(0, unbiased=False) + bn.eps).sqrt()
    expected = torch.stack([-(x[..., 0].amin(1) - mean[0]) / std[0], 2 * (x[..., 1].amax(1) - mean[1]) / std[1],
                            torch.zeros(4, dtype=torch.float64)], dim=-1) + bn.bias.detach()
    torch.testing.assert_close(out, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("make", [lambda bn: bn.eval(), lambda bn: setattr(bn, "momentum", None) or bn])
def test_a_batch_norm_the_kernels_do_not_cover_runs_unfused_with_the_same_result(make):
    h = _tied((4, 5, 3), torch.float64, 6).requires_grad_(True)
    linear = _linear(3, 3, torch.float64, 10)
    ours_bn, ref_bn = make(_bn(3, torch.float64, 7)), make(_bn(3, torch.float64, 7))
    assert not fusable(ours_bn)
    out, ref = linear_batch_norm_max_pool(h, linear, ours_bn, 1), _reference_linear_bn_pool(h, linear, ref_bn)
    torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(ours_bn.running_var, ref_bn.running_var, rtol=1e-12, atol=1e-12)


def _two_layers(I: int, D: int, C: int, dtype: torch.dtype, seed: int) -> tuple[nn.Linear, nn.Linear]:
    torch.manual_seed(seed)
    return nn.Linear(I, D).to(dtype), nn.Linear(D, C, bias=False).to(dtype)


@pytest.mark.parametrize("K", [16, 32])  # ties in rows >= 8 and in row 31 (the int32 bit set's sign bit)
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 1e-4)])
@pytest.mark.parametrize("threads", [1, 2])
def test_two_layer_max_pool_equals_the_layers_then_amax_in_values_and_weight_gradients(K, dtype, tol, threads):
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        G, I, D, C = 7, 3, 8, 6
        x = torch.randn(G, K, I, dtype=dtype, generator=torch.Generator().manual_seed(K))
        x[:, K - 1] = x[:, 9]  # a repeated neighbour: rows 9 and K - 1 tie in every channel
        x[:, 2] = x[:, 0]
        first, second = _two_layers(I, D, C, dtype, 0)
        out = two_layer_max_pool(x, first, second, 1)
        ref = (torch.relu(first(x)) @ second.weight.t()).amax(1)
        assert out.shape == ref.shape == (G, C)
        torch.testing.assert_close(out, ref, rtol=tol, atol=tol)
        w = torch.randn(G, C, dtype=dtype)
        params = [first.weight, first.bias, second.weight]
        for a, b in zip(torch.autograd.grad((out * w).sum(), params), torch.autograd.grad((ref * w).sum(), params)):
            torch.testing.assert_close(a, b, rtol=tol, atol=tol)
    finally:
        torch.set_num_threads(before)


def test_two_layer_max_pool_runs_unfused_for_an_input_that_takes_a_gradient():
    x = torch.randn(5, 16, 3, dtype=torch.float64, requires_grad=True)
    first, second = _two_layers(3, 8, 6, torch.float64, 1)
    out = two_layer_max_pool(x, first, second, 1)
    ref = (torch.relu(first(x)) @ second.weight.t()).amax(1)
    torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-12)
    (gx,) = torch.autograd.grad(out.sum(), x)
    (gx_ref,) = torch.autograd.grad(ref.sum(), x)
    torch.testing.assert_close(gx, gx_ref, rtol=1e-12, atol=1e-12)
