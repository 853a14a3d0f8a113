import pytest
import torch

from perception.dfm import (DFMHead, DiscreteEulerSampler, MixturePath, PolynomialSchedule, expected_index_mse,
                            generalized_kl, posterior_cross_entropy)

flow_matching = pytest.importorskip("flow_matching")
from flow_matching.loss import MixturePathGeneralizedKL  # noqa: E402
from flow_matching.path import MixtureDiscreteProbPath  # noqa: E402
from flow_matching.path.scheduler import PolynomialConvexScheduler  # noqa: E402

B, D, K = 64, 6, 60


def test_mixture_path_matches_flow_matching():
    ours = MixturePath(PolynomialSchedule(2.0))
    ref = MixtureDiscreteProbPath(PolynomialConvexScheduler(n=2.0))
    g = torch.Generator().manual_seed(0)
    x0, x1 = torch.randint(0, K, (B, D), generator=g), torch.randint(0, K, (B, D), generator=g)
    t = torch.rand(B, generator=g)
    torch.manual_seed(5)
    a = ours.sample(x0, x1, t)
    torch.manual_seed(5)
    b = ref.sample(x0, x1, t).x_t
    assert torch.equal(a, b)
    # endpoints
    assert torch.equal(ours.sample(x0, x1, torch.zeros(B)), x0)
    assert torch.equal(ours.sample(x0, x1, torch.ones(B)), x1)


def test_generalized_kl_matches_flow_matching():
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(B, D, K, generator=g, dtype=torch.float64)
    x1 = torch.randint(0, K, (B, D), generator=g)
    xt = torch.where(torch.rand(B, D, generator=g) < 0.5, x1, torch.randint(0, K, (B, D), generator=g))
    t = torch.rand(B, generator=g, dtype=torch.float64) * 0.999
    ours = generalized_kl(logits, x1, xt, t, PolynomialSchedule(2.0))
    ref = MixturePathGeneralizedKL(MixtureDiscreteProbPath(PolynomialConvexScheduler(n=2.0)), reduction="none")(logits, x1, xt, t)
    torch.testing.assert_close(ours, ref, rtol=1e-12, atol=1e-12)
    assert (ours >= -1e-12).all()


def test_ce_and_mse_terms():
    x1 = torch.randint(0, K, (B, D))
    sharp = torch.full((B, D, K), -1e4)
    sharp.scatter_(-1, x1.unsqueeze(-1), 0.0)
    assert posterior_cross_entropy(sharp, x1).max() < 1e-6
    assert expected_index_mse(sharp, x1).max() < 1e-6
    flat = torch.zeros(B, D, K)
    torch.testing.assert_close(posterior_cross_entropy(flat, x1), torch.full((B, D), torch.log(torch.tensor(K * 1.0)).item()))
    torch.testing.assert_close(expected_index_mse(flat, x1), (x1.float() - (K - 1) / 2) ** 2)


def test_expected_form_charges_far_mass_that_the_paper_form_ignores():
    """A "lever": mass on a far bin that puts the mean exactly on the truth. The paper's squared
    error of the expected index is 0 there; the expected squared error is the paper's term plus
    the variance, so it is not."""
    K = 60
    x1 = torch.tensor([[20]])
    p = torch.zeros(1, 1, K, dtype=torch.float64)
    p[0, 0, 0], p[0, 0, 25] = 0.2, 0.8  # mean 0.8 * 25 = 20 = the true index
    logits = p.clamp_min(1e-300).log()
    assert expected_index_mse(logits, x1).item() < 1e-12
    var = 0.2 * 20**2 + 0.8 * 5**2
    assert abs(expected_index_mse(logits, x1, form="expected").item() - var) < 1e-9
    # In general: expected form = mean form + variance of the index under p.
    logits = torch.randn(B, D, K, dtype=torch.float64)
    x1 = torch.randint(0, K, (B, D))
    q = logits.softmax(-1)
    k = torch.arange(K, dtype=torch.float64)
    var = (q * k**2).sum(-1) - (q * k).sum(-1) ** 2
    torch.testing.assert_close(expected_index_mse(logits, x1, form="expected"), expected_index_mse(logits, x1) + var)
    torch.testing.assert_close(expected_index_mse(logits, x1, normalize=True, form="expected"),
                               expected_index_mse(logits, x1, form="expected") / (K - 1) ** 2)


def exact_posterior(q: torch.Tensor, schedule: PolynomialSchedule):
    """The true x1-posterior of the uniform-source mixture path for a data distribution q (D, K)."""
    K = q.shape[-1]

    def posterior(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        k = schedule.kappa(t).view(-1, 1, 1)
        onehot = torch.nn.functional.one_hot(x_t, K).double()
        w = q.unsqueeze(0) * ((1 - k) / K + k * onehot)
        return torch.log(w / w.sum(-1, keepdim=True))
    return posterior


@pytest.mark.parametrize("method", ["exact", "euler"])
def test_sampler_reaches_target_distribution(method):
    g = torch.Generator().manual_seed(2)
    Ks = 12  # the sampler is generic in K; a small vocabulary keeps the Monte Carlo error small
    q = torch.softmax(2 * torch.randn(D, Ks, generator=g, dtype=torch.float64), -1)
    sched = PolynomialSchedule(2.0)
    sampler = DiscreteEulerSampler(sched, step_size=0.1, method=method)
    n = 8000
    x_init = torch.randint(0, Ks, (n, D), generator=g)
    out = sampler.sample(exact_posterior(q, sched), x_init, generator=g, final="sample")
    hist = torch.stack([torch.bincount(out.x[:, d], minlength=Ks) for d in range(D)]).double() / n
    tv = 0.5 * (hist - q).abs().sum(-1)
    # exact-kappa steps: only Monte Carlo error; first-order Euler: a small discretization bias.
    assert tv.max() < (0.03 if method == "exact" else 0.06), tv


def test_sampler_trace_and_argmax():
    sched = PolynomialSchedule(2.0)
    sampler = DiscreteEulerSampler(sched, 0.1)
    target = torch.arange(D) * 7

    def posterior(x, t):
        return torch.nn.functional.one_hot(target, K).double().log().clamp_min(-50).expand(x.shape[0], D, K)

    out = sampler.sample(posterior, torch.zeros(3, D, dtype=torch.long), return_trace=True)
    assert torch.equal(out.x, target.expand(3, D))
    assert out.trace.states.shape == (11, 3, D) and out.trace.probs.shape == (10, 3, D, K)


def test_head_shapes():
    head = DFMHead(feature_dim=16, num_bins=K, hidden=32, num_layers=2, bin_embedding=4, time_embedding=8)
    out = head(torch.randn(5, 16), torch.randint(0, K, (5, D)), torch.rand(5))
    assert out.shape == (5, D, K)
