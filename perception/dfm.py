"""Stage 1: discrete flow matching over d = 6 pose dimensions x K bins (path, losses, sampler, head).

Time convention: forward, as in `flow_matching`: t = 0 is the uniform source, t = 1 the data.
The paper writes the same process in backward time (noise at t = 1, data at t = 0); substituting
t -> 1 - t and kappa -> 1 - kappa turns its equations into these.

Mixture path: x_t^i = x_1^i with probability kappa_t, else x_0^i ~ U{0..K-1}; kappa_t = t**n (n = 2).
The network is an x1-posterior p_{1|t}(x_1^i | x_t, P): logits (B, d, K).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from perception.encoder import TimeEmbedding, mlp, plain_forward
from perception.weight_cache import weight_cached


@dataclass
class PolynomialSchedule:
    """kappa_t = t**power and its time derivative."""

    power: float = 2.0

    def kappa(self, t: Tensor) -> Tensor:
        return t**self.power

    def d_kappa(self, t: Tensor) -> Tensor:
        return self.power * t ** (self.power - 1)


class MixturePath:
    """Factorized mixture path between a source and a target bin per dimension."""

    def __init__(self, schedule: PolynomialSchedule):
        self.schedule = schedule

    def sample(self, x_0: Tensor, x_1: Tensor, t: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """x_0, x_1 (B, d) long, t (B,) -> x_t (B, d): each entry is x_0 w.p. 1 - kappa_t, else x_1.

        The uniform draw is compared with 1 - kappa_t, so the same RNG stream gives the same x_t
        as `flow_matching`'s MixtureDiscreteProbPath (the tests check this).
        """
        sigma = (1 - self.schedule.kappa(t)).unsqueeze(-1)
        u = torch.rand(x_1.shape, generator=generator, device=x_1.device)
        return torch.where(u < sigma, x_0, x_1)


def generalized_kl(logits: Tensor, x_1: Tensor, x_t: Tensor, t: Tensor, schedule: PolynomialSchedule) -> Tensor:
    """The paper's generalized KL per element (Gat et al. 2024).

    l^i = -kdot/(1-k) [ p_{1|t}(x_t^i) - delta(x_1^i, x_t^i) + (1 - delta(x_1^i, x_t^i)) log p_{1|t}(x_1^i) ]

    Args:
        logits: (B, d, K); x_1, x_t: (B, d) long; t: (B,).
    Returns:
        (B, d) loss (>= 0).
    """
    log_p = torch.log_softmax(logits, dim=-1)
    log_p_x1 = log_p.gather(-1, x_1.unsqueeze(-1)).squeeze(-1)
    p_xt = log_p.gather(-1, x_t.unsqueeze(-1)).squeeze(-1).exp()
    same = (x_t == x_1).to(log_p.dtype)
    weight = (schedule.d_kappa(t) / (1 - schedule.kappa(t))).unsqueeze(-1)
    return -weight * (p_xt - same + (1 - same) * log_p_x1)


def posterior_cross_entropy(logits: Tensor, x_1: Tensor) -> Tensor:
    """(B, d, K), (B, d) -> (B, d) cross-entropy of the x1-posterior against the true bin."""
    return F.cross_entropy(logits.transpose(1, 2), x_1, reduction="none")


def expected_index_mse(logits: Tensor, x_1: Tensor, normalize: bool = False, form: str = "mean") -> Tensor:
    """(B, d, K), (B, d) -> (B, d) squared index error of the posterior against the true index.

    form "mean" (the paper's): (sum_k p_k k - k*)^2, the squared error of the expected index.
    form "expected": sum_k p_k (k - k*)^2, the expected squared error; it equals the "mean" form
    plus the posterior's variance, so mass far from the truth costs its squared distance even
    when it leaves the mean where it should be.
    In bins (the paper's letter), or with `normalize` in units of the index range (k / (K - 1)).
    """
    K = logits.shape[-1]
    k = torch.arange(K, device=logits.device, dtype=logits.dtype)
    p = logits.softmax(-1)
    x = x_1.to(logits.dtype)
    if form == "mean":
        err2 = ((p * k).sum(-1) - x) ** 2
    elif form == "expected":
        err2 = (p * (k - x.unsqueeze(-1)) ** 2).sum(-1)
    else:
        raise ValueError(f"form must be 'mean' or 'expected'. Got {form!r}.")
    return err2 / (K - 1) ** 2 if normalize else err2


@dataclass
class DiscreteTrace:
    """What the sampler saw, for visual debugging.

    Attributes:
        times: (S,) step start times.
        states: (S + 1, B, d) bins before each step and the final bins.
        probs: (S, B, d, K) posterior p_{1|t} at each step.
    """

    times: Tensor
    states: Tensor
    probs: Tensor


@dataclass
class DiscreteSample:
    """Sampler output: final bins (B, d), final-step posterior (B, d, K), optional trace."""

    x: Tensor
    probs: Tensor
    trace: DiscreteTrace | None = field(default=None)
    # Posterior at t = 0 (x_t is pure noise, so this is the network's direct p(b | P)) and the
    # mean posterior over all steps.
    first_probs: Tensor | None = field(default=None)
    mean_probs: Tensor | None = field(default=None)


class DiscreteEulerSampler:
    """Euler simulation of the mixture-path CTMC from uniform noise (t = 0) to data (t = 1).

    One step from t to t + h draws x_{t+h}^i from (1 - lam) delta(x_t^i) + lam p_{1|t}(. | x_t):
    the probability-velocity u_t = kdot/(1-k) (p_{1|t} - delta(x_t)) times h ("euler", the paper's
    first-order update, lam = h kdot/(1-k) clipped to 1), or lam = (k_{t+h} - k_t)/(1 - k_t)
    ("exact": keeps the mixture marginal exact given the exact posterior). The last step returns
    the posterior's argmax (or a draw from it), and its probabilities are the estimate's
    p(b | P).
    """

    def __init__(self, schedule: PolynomialSchedule, step_size: float = 0.1, method: str = "euler"):
        if method not in ("euler", "exact"):
            raise ValueError(f"method must be 'euler' or 'exact'. Got {method!r}.")
        self.schedule, self.step_size, self.method = schedule, step_size, method

    def time_grid(self, device: torch.device | None = None) -> Tensor:
        n = max(1, round(1.0 / self.step_size))
        return torch.linspace(0.0, 1.0, n + 1, device=device)

    def jump_probabilities(self, grid: Tensor) -> list[Tensor]:
        """Per step (but the last) the 0-d jump probability lam (see the class docstring)."""
        lams = []
        for i in range(len(grid) - 2):
            t, t_next = grid[i], grid[i + 1]
            k, k_next = self.schedule.kappa(t), self.schedule.kappa(t_next)
            if self.method == "euler":
                lam = (t_next - t) * self.schedule.d_kappa(t) / (1 - k)
            else:
                lam = (k_next - k) / (1 - k)
            lams.append(lam.clamp(0.0, 1.0))
        return lams

    @torch.no_grad()
    def sample(self, posterior, x_init: Tensor, generator: torch.Generator | None = None,
               final: str = "argmax", return_trace: bool = False, keep: tuple[str, ...] = ("first", "mean")) -> DiscreteSample:
        """Run the sampler.

        Args:
            posterior: callable (x_t (B, d) long, t (B,)) -> logits (B, d, K). If it also has a
                method `step(x_t, i)` (e.g. `ConditionedDFM`), that is called at grid step i instead.
            x_init: (B, d) long source draw.
            generator: torch RNG for the jumps.
            final: "argmax" or "sample" at the last step.
            return_trace: keep every step's state and posterior.
            keep: which of the first-step and mean posteriors to return (the others come back None;
                what they cost is small but not nothing at batch 1).
        """
        grid = self.time_grid(x_init.device)
        lams = self.jump_probabilities(grid)
        cannot_jump = [bool(lam == 0) for lam in lams]
        step = getattr(posterior, "step", None)
        x = x_init.clone()
        B = x.shape[0]
        states, probs_all = [x.clone()], []
        p = first = None
        total = 0.0
        n = len(grid) - 1
        # A step with no chance of a jump (the Euler update's kappa' is 0 at t = 0) whose posterior
        # nobody keeps changes nothing: skip its network call but make its draws (the uniform jump
        # test, then `categorical`'s Exp(1) per bin of the float32 posterior), so every later draw
        # is the same. Needs the bin count: `posterior.num_bins`.
        num_bins = getattr(posterior, "num_bins", None)
        skippable = num_bins is not None and not return_trace and "first" not in keep and "mean" not in keep
        for i in range(n):
            if skippable and i < n - 1 and cannot_jump[i]:
                torch.rand(x.shape, generator=generator, device=x.device)
                exponential_draws(x.numel(), num_bins, torch.float32, x.device, generator)
                continue
            logits = step(x, i) if step is not None else posterior(x, grid[i].expand(B))
            p = logits.float().softmax(-1)
            if first is None and "first" in keep:
                first = p
            if "mean" in keep:
                total = total + p
            if return_trace:
                probs_all.append(p)
            if i == n - 1:
                x = p.argmax(-1) if final == "argmax" else categorical(p, generator)
            else:
                jump = torch.rand(x.shape, generator=generator, device=x.device) < lams[i]
                x = torch.where(jump, categorical(p, generator), x)
            if return_trace:
                states.append(x.clone())
        assert p is not None
        trace = DiscreteTrace(grid[:-1], torch.stack(states), torch.stack(probs_all)) if return_trace else None
        mean = total / n if "mean" in keep else None
        return DiscreteSample(x=x, probs=p, trace=trace, first_probs=first, mean_probs=mean)


def categorical(p: Tensor, generator: torch.Generator | None) -> Tensor:
    """(..., K) probabilities -> (...) long draws: argmax_k p_k / q_k with q_k ~ Exp(1), the
    exponential form of the Gumbel-max trick. It is what `torch.multinomial(p, 1)` computes, draw
    for draw (tests/perception/test_speed.py), without its input checks. It takes the same numbers
    from the generator as multinomial does, so a seeded run draws what it drew before."""
    flat = p.reshape(-1, p.shape[-1])
    q = exponential_draws(flat.shape[0], flat.shape[1], flat.dtype, flat.device, generator)
    return (flat / q).argmax(-1).view(p.shape[:-1])


def exponential_draws(rows: int, num_bins: int, dtype: torch.dtype, device: torch.device,
                      generator: torch.Generator | None) -> Tensor:
    """The (rows, K) Exp(1) variates `categorical` draws for `rows` distributions over K bins; a
    caller that skips a draw calls this to keep the generator where the draw would leave it."""
    return torch.empty((rows, num_bins), dtype=dtype, device=device).exponential_(1, generator=generator)


class DFMHead(nn.Module):
    """x1-posterior network: logits (B, d, K) from point features, the current bins and t.

    Each dimension's current bin has its own embedding table, so the head sees the whole noisy
    state x_t (all six dimensions) when predicting each dimension's posterior.
    """

    def __init__(self, feature_dim: int, num_bins: int, hidden: int, num_layers: int, bin_embedding: int,
                 time_embedding: int, num_dims: int = 6):
        super().__init__()
        self.num_bins, self.num_dims = num_bins, num_dims
        self.embed = nn.Embedding(num_dims * num_bins, bin_embedding)
        self.time = TimeEmbedding(time_embedding)
        self.net = mlp(feature_dim + num_dims * bin_embedding + self.time.dim, hidden, num_dims * num_bins, num_layers)
        self.register_buffer("offsets", torch.arange(num_dims) * num_bins, persistent=False)

    def forward(self, feat: Tensor, x_t: Tensor, t: Tensor) -> Tensor:
        """feat (B, F), x_t (B, d) long, t (B,) -> (B, d, K)."""
        e = self.embed(x_t + self.offsets).flatten(1)
        h = torch.cat([feat, e, self.time(t)], dim=-1)
        return self.net(h).view(-1, self.num_dims, self.num_bins)


class ConditionedDFM:
    """Inference-only `DFMHead` on fixed features and a fixed time grid: what every sampler step
    reuses is computed once.

    The head's first layer W [feat, e(x_t), tau(t)] + b splits into W_f feat + b (once per
    cloud), W_tau tau(t_i) (once per grid step) and W_e e(x_t) = sum_d T_d[x_t^d], where the
    table T_d = E_d W_{e,d}^T (d K x hidden, once per call) holds every bin embedding already
    projected. The same sums in another order: equal to `DFMHead.forward` up to float32 rounding
    (tests/perception/test_speed.py).
    """

    def __init__(self, head: DFMHead, feat: Tensor, times: Tensor):
        first = head.net[0]
        F_dim = feat.shape[-1]
        E = head.embed.embedding_dim
        d, K = head.num_dims, head.num_bins
        W = first.weight
        W_f, W_e, W_t = W[:, :F_dim], W[:, F_dim:F_dim + d * E], W[:, F_dim + d * E:]
        self.head = head
        self.base = torch.addmm(first.bias, feat, W_f.t())  # (B, hidden)

        def tables() -> tuple[Tensor, Tensor]:
            # Row d * K + k: bin k of dimension d through its slice of the first layer.
            emb = head.embed.weight.view(d, K, E)
            table = torch.bmm(emb, W_e.view(W.shape[0], d, E).permute(1, 2, 0)).reshape(d * K, W.shape[0])
            return table, head.time(times) @ W_t.t()  # (d K, hidden), (S, hidden)

        self.table, self.time_proj = weight_cached(head, "_step_cache", (head.embed.weight, first.weight), tables,
                                                   (times.device, tuple(times.tolist())))
        self.rest = plain_forward(list(head.net)[1:])

    @property
    def num_bins(self) -> int:
        return self.head.num_bins

    def step(self, x_t: Tensor, i: int) -> Tensor:
        """x_t (B, d) long at grid step i -> logits (B, d, K)."""
        h = self.table[x_t + self.head.offsets].sum(1)
        h += self.base
        h += self.time_proj[i]
        return self.rest(h).view(-1, self.head.num_dims, self.head.num_bins)

