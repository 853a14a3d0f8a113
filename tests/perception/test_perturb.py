"""Cloud perturbations for the robustness checks."""
import numpy as np
import pytest

from perception.perturb import PerturbedSamples, occluding_edge, stray_points


def _cloud(n=1024, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-0.05, 0.05, (n, 3)) + np.array([0.0, 0.0, 0.6])).astype(np.float32)


def test_occluding_edge_hides_a_contiguous_fifth_to_two_fifths():
    p = _cloud()
    for seed in range(20):
        out = occluding_edge(p, np.random.default_rng(seed))
        assert out.shape == p.shape
        kept = np.unique(out, axis=0)
        assert 0.6 * len(p) - 2 <= len(kept) <= 0.8 * len(p) + 2
        # Contiguous: the hidden points are those beyond one line in the image.
        hidden = np.array([not (out == q).all(1).any() for q in p])
        uv = p[:, :2] / p[:, 2:]
        direction = uv[hidden].mean(0) - uv[~hidden].mean(0)
        s = uv @ direction
        assert s[hidden].min() >= s[~hidden].max() - 1e-6 or np.mean(s[hidden] > np.median(s)) > 0.95


def test_stray_points_replace_two_percent_within_the_grown_box():
    p = _cloud()
    out = stray_points(p, np.random.default_rng(1))
    changed = ~(out == p).all(1)
    assert changed.sum() == round(0.02 * len(p))
    lo, hi = p.min(0), p.max(0)
    assert (out >= lo - (hi - lo) / 2 - 1e-6).all() and (out <= hi + (hi - lo) / 2 + 1e-6).all()


def test_perturbed_samples_are_deterministic_per_index():
    samples = [{"points": _cloud(seed=i), "category": "can"} for i in range(3)]
    a, b = PerturbedSamples(samples, "stray-points", seed=4), PerturbedSamples(samples, "stray-points", seed=4)
    assert np.array_equal(a[2]["points"], b[2]["points"]) and not np.array_equal(a[2]["points"], samples[2]["points"])
    assert a[1]["category"] == "can"
    with pytest.raises(ValueError, match="--perturb"):
        PerturbedSamples(samples, "fog")
