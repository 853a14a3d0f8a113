import numpy as np
import torch

from perception.encoder import PointNet2Encoder
from perception.max_pool import max_pool
from perception.processor import prepare_dataset, to_torch
from tests.perception.conftest import tiny_encoder


def test_encoder_shapes_and_batch_independence(samples):
    cfg = tiny_encoder()
    batch = to_torch(prepare_dataset(samples[:3], "gravity", cfg))
    enc = PointNet2Encoder(cfg).eval()
    keys = ("idx1", "nbr1", "idx2", "nbr2")
    out = enc(batch["points"], *[batch[k] for k in keys])
    assert out.shape == (3, cfg.feature_dim)
    one = enc(batch["points"][:1], *[batch[k][:1] for k in keys])
    torch.testing.assert_close(one, out[:1], rtol=1e-5, atol=1e-5)


def test_sa1_norm_switches_batchnorm_in_the_first_level_only():
    with_norm = PointNet2Encoder(tiny_encoder(sa1_norm=True))
    without = PointNet2Encoder(tiny_encoder(sa1_norm=False))
    bn = lambda m: sum(isinstance(x, torch.nn.BatchNorm1d) for x in m.modules())  # noqa: E731
    assert bn(with_norm.sa1) == len(with_norm.cfg.sa1_mlp) and bn(without.sa1) == 0
    assert bn(with_norm.sa2) == bn(without.sa2) == len(without.cfg.sa2_mlp)


def test_inference_pooling_equals_training_pooling(samples):
    # amax without gradients, max(dim).values with them: the same features either way
    cfg = tiny_encoder()
    batch = to_torch(prepare_dataset(samples[:4], "gravity", cfg))
    enc = PointNet2Encoder(cfg).eval()
    args = [batch[k] for k in ("points", "idx1", "nbr1", "idx2", "nbr2")]
    with_grad = enc(*args)
    assert with_grad.requires_grad
    with torch.no_grad():
        without = enc(*args)
    # Without gradients each BatchNorm is folded into its Linear: the same features up to rounding.
    torch.testing.assert_close(with_grad.detach(), without, rtol=1e-5, atol=1e-6)
    x = torch.randn(3, 5, 7, 4, requires_grad=True)
    with torch.no_grad():
        assert torch.equal(max_pool(x, 2), x.max(dim=2).values)
    g = torch.autograd.grad(with_grad.sum(), next(enc.parameters()))[0]
    assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_inference_buffers_serve_inference_mode_and_no_grad_calls_in_either_order():
    from perception.config import EncoderConfig
    from perception.encoder import PointNet2Encoder, release_workspace
    from perception.processor import compute_grouping

    torch.manual_seed(0)
    cfg = EncoderConfig()
    enc = PointNet2Encoder(cfg).eval()
    pts = torch.rand(2, cfg.num_points, 3) * 0.1
    groups = [compute_grouping(p.numpy(), cfg) for p in pts]
    args = [torch.as_tensor(np.stack([getattr(g, k) for g in groups])) for k in ("idx1", "nbr1", "idx2", "nbr2")]
    release_workspace()
    with torch.inference_mode():
        a = enc(pts, *args)
    with torch.no_grad():  # buffers from inference mode may not be written here
        b = enc(pts, *args)
    with torch.inference_mode():
        c = enc(pts, *args)
    assert torch.equal(a, b) and torch.equal(a, c)


def test_the_pooled_mlp_equals_the_mlp_then_the_max_in_values_and_gradients():
    # `PointMLP.pooled` moves the last bias and ReLU after the max and fuses the last layers with
    # it (max_pool.py); the BatchNorm's scale may be negative, and its statistics are over every row.
    from perception.encoder import PointMLP

    for norm, input_grad in ((False, True), (False, False), (True, True), (True, False)):
        torch.manual_seed(0)
        net = PointMLP(5, (8, 6), norm=norm).double().train()
        with torch.no_grad():
            for m in net.modules():
                if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.Linear)) and m.bias is not None:
                    m.weight.copy_(torch.randn_like(m.weight))
                    m.bias.copy_(torch.randn_like(m.bias))
        # Without an input gradient (SA1's offsets) the two-layer MLP takes the fused kernel.
        x = torch.randn(4, 7, 9, 5, dtype=torch.float64, requires_grad=input_grad)
        params = [x, *net.parameters()] if input_grad else list(net.parameters())
        ref = net(x).amax(2)
        out = net.pooled(x, 2)
        assert out.shape == ref.shape == (4, 7, 6) and (ref == 0).any() and (ref > 0).any()
        torch.testing.assert_close(out, ref, rtol=1e-12, atol=1e-12)
        w = torch.randn_like(ref)
        for g_out, g_ref in zip(torch.autograd.grad((out * w).sum(), params), torch.autograd.grad((ref * w).sum(), params)):
            torch.testing.assert_close(g_out, g_ref, rtol=1e-12, atol=1e-12)


def test_max_pool_gradient_goes_to_the_maximum_and_is_shared_evenly_among_ties():
    torch.manual_seed(0)
    x = torch.randn(3, 5, 6, 4, dtype=torch.float64)
    x[:, :, 4] = x[:, :, 1]  # a neighbourhood holding a repeated point: rows 1 and 4 tie everywhere
    x[0, 0, 1] = 10.0  # and one clear maximum
    x[0, 0, 4] = 10.0
    x[1, 1, 2] = 20.0
    x.requires_grad_(True)
    g = torch.randn(3, 5, 4, dtype=torch.float64)
    (ours,) = torch.autograd.grad((max_pool(x, 2) * g).sum(), x)
    (ref,) = torch.autograd.grad((x.amax(dim=2) * g).sum(), x)
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-15)
    torch.testing.assert_close(ours[0, 0, 1], g[0, 0] / 2)
    torch.testing.assert_close(ours[1, 1, 2], g[1, 1])
    assert torch.equal(ours[1, 1, 1], torch.zeros(4, dtype=torch.float64))
    assert torch.equal(max_pool(x, 2), x.amax(dim=2))


def test_gather_equals_advanced_indexing_in_values_and_gradient():
    from perception.encoder import gather

    g = torch.Generator().manual_seed(3)
    x = torch.randn(3, 10, 5, dtype=torch.float64, generator=g, requires_grad=True)
    idx = torch.randint(0, 10, (3, 4, 6), generator=g)  # repeated indices: gradients add up
    upstream = torch.randn(3, 4, 6, 5, dtype=torch.float64, generator=g)
    y = gather(x, idx)
    expected = x[torch.arange(3).view(3, 1, 1), idx]
    assert y.shape == (3, 4, 6, 5) and torch.equal(y, expected)
    grad, = torch.autograd.grad(y, x, upstream)
    grad_ref, = torch.autograd.grad(expected, x, upstream)
    assert torch.allclose(grad, grad_ref, rtol=0, atol=1e-12) and grad.abs().sum() > 0
    assert torch.equal(gather(x.detach()[..., 0], idx[:, 0]), x.detach()[..., 0][torch.arange(3).view(3, 1), idx[:, 0]])
