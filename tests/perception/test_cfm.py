import math

import pytest
import torch

from perception.bins import PoseBins
from perception.cfm import (EulerODESolver, OTPath, ResidualScale, noise_probs, pose_to_residual, residual_to_pose,
                            sample_mixture, top_n)
from perception.geometry import euler_to_matrix, geodesic_angle


def test_ode_integrates_constant_field_exactly():
    z0 = torch.randn(8, 6, dtype=torch.float64)
    v = torch.randn(8, 6, dtype=torch.float64)
    z1, traj = EulerODESolver(0.1).integrate(lambda z, t: v, z0, return_trace=True)
    torch.testing.assert_close(z1, z0 + v, rtol=0, atol=1e-14)
    assert traj.shape == (11, 8, 6)


@pytest.mark.parametrize("step", [0.1, 0.25, 0.5, 1.0])
def test_ode_follows_the_ot_conditional_field_exactly(step):
    # u_t(z | z1) = (z1 - z) / (1 - t) (sigma_min = 0) moves in straight lines: Euler is exact.
    target = torch.randn(4, 6, dtype=torch.float64)
    z0 = torch.randn(4, 6, dtype=torch.float64)
    z1, _ = EulerODESolver(step).integrate(lambda z, t: (target - z) / (1 - t.unsqueeze(-1)), z0)
    torch.testing.assert_close(z1, target, rtol=0, atol=1e-12)


def test_ot_path_endpoints_and_velocity():
    path = OTPath(sigma_min=1e-3)
    z0, z1 = torch.randn(5, 6), torch.randn(5, 6)
    zt, u = path.sample(z0, z1, torch.zeros(5))
    torch.testing.assert_close(zt, z0)
    zt1, _ = path.sample(z0, z1, torch.ones(5))
    torch.testing.assert_close(zt1, z1 + 1e-3 * z0)
    torch.testing.assert_close(u, z1 - (1 - 1e-3) * z0)


def bins60() -> PoseBins:
    return PoseBins.create(60, [-0.05] * 3, [0.05] * 3)


def test_residual_round_trip():
    bins = bins60()
    scale = ResidualScale.from_bins(bins)
    g = torch.Generator().manual_seed(0)
    Ra = euler_to_matrix(torch.randn(10, 3, generator=g, dtype=torch.float64))
    Ta = torch.randn(10, 3, generator=g, dtype=torch.float64) * 0.02
    R = Ra @ euler_to_matrix(0.05 * torch.randn(10, 3, generator=g, dtype=torch.float64))
    T = Ta + 0.003 * torch.randn(10, 3, generator=g, dtype=torch.float64)
    z = pose_to_residual(Ra, Ta, R, T, scale)
    R2, T2 = residual_to_pose(Ra, Ta, z, scale)
    assert geodesic_angle(R, R2).max() < 1e-12 and (T - T2).abs().max() < 1e-15
    assert z.abs().max() < 10  # O(1) in bin units


def test_mixture_sampling_follows_the_weights():
    bins = bins60()
    probs = torch.zeros(1, 6, 60)
    probs[0, :, 10], probs[0, :, 20] = 0.75, 0.25
    idx, p = top_n(probs, 2)
    assert idx[0, 0, 0] == 10 and idx[0, 0, 1] == 20
    n = 4000
    v = sample_mixture(bins, idx.expand(n, 6, 2), p.expand(n, 6, 2), 0.3, torch.Generator().manual_seed(1))
    got = bins.to_index(v)
    frac10 = (got < 15).double().mean(0)  # nearer the first component than the second
    assert ((frac10 - 0.75).abs() < 0.03).all()
    assert (((got - 10).abs() <= 2) | ((got - 20).abs() <= 2)).all()
    # within a component the spread is sigma_bins bin widths
    w = torch.tensor(bins.width, dtype=torch.float64)
    off = bins.diff(v, bins.centers(torch.full_like(got, 10)))[got < 15] / w.expand(n, 6)[got < 15]
    assert abs(off.std().item() - 0.3) < 0.02


def test_noise_probs_peak_near_truth():
    bins = bins60()
    x1 = torch.tensor([[0, 30, 59, 5, 30, 55]])
    p = noise_probs(bins, x1.expand(500, 6), 1.0, torch.Generator().manual_seed(0))
    off = (p.argmax(-1) - x1).abs()
    off[:, [0, 2]] = torch.minimum(off[:, [0, 2]], 60 - off[:, [0, 2]])  # periodic
    assert off.float().mean() < 1.5 and torch.allclose(p.sum(-1), torch.ones(500, 6))


@pytest.mark.parametrize("mode", ["hypothesis", "anchor"])
def test_symmetric_target_is_the_family_member_nearest_the_flow_start(samples, mode):
    from perception.model import Flow6D
    from perception.processor import prepare_dataset
    from perception.train import build_model
    from tests.perception.conftest import tiny_train

    cfg = tiny_train("-", max_steps=1)
    cfg.flow6d.cfm.symmetric_target = mode
    model = build_model(cfg, prepare_dataset(samples[:8], "gravity", cfg.flow6d.encoder))
    assert isinstance(model, Flow6D)
    yaw = lambda a: euler_to_matrix(torch.tensor([[0.0, 0.0, a]], dtype=torch.float64))  # noqa: E731
    R_a, T_a, R_gt = yaw(0.3), torch.zeros(1, 3, dtype=torch.float64), yaw(2.5)
    z0 = torch.tensor([[0.0, 0.0, 0.4 / model.scale.rot, 0.0, 0.0, 0.0]])  # start 0.4 rad past the anchor
    hypothesis = yaw(0.7)
    upright = model.symmetric_target(R_gt, R_a, T_a, z0, torch.tensor([0]))
    torch.testing.assert_close(upright, hypothesis if mode == "hypothesis" else R_a)
    # Not symmetric: the truth itself, whatever the start.
    torch.testing.assert_close(model.symmetric_target(R_gt, R_a, T_a, z0, torch.tensor([1])), R_gt)


def test_endpoint_parameterization_gives_the_path_velocity_and_lands_on_the_endpoint():
    torch.manual_seed(0)
    path = OTPath(sigma_min=1e-4)
    z0, z1, t = torch.randn(5, 6, dtype=torch.float64), torch.randn(5, 6, dtype=torch.float64), torch.rand(5, dtype=torch.float64) * 0.9
    z_t, u = path.sample(z0, z1, t)
    torch.testing.assert_close(path.velocity_from_endpoint(z1, z_t, t), u)
    # An exact endpoint predictor integrates to z1 (up to sigma_min) with the coarse 0.1 step.
    z, _ = EulerODESolver(0.1).integrate(lambda z, tt: path.velocity_from_endpoint(z1, z, tt), z0)
    torch.testing.assert_close(z, z1, atol=1e-3, rtol=0)
