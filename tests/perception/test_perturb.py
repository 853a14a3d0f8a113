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


def test_occluded_copies_cut_points_and_part_labels_alike_and_keep_the_labels():
    from perception.train import occluded_copies

    samples = []
    for i in range(10):
        p = _cloud(seed=i)
        samples.append({"points": p, "part_labels": (p[:, 0] > 0).astype(np.int8), "T_cam_part": np.eye(4)[None] * i,
                        "category": "laptop"})
    copies = occluded_copies(samples, 10, 0.3, seed=2)
    assert len(copies) == 3 and occluded_copies(samples, 10, 0.0, seed=2) == []
    again = occluded_copies(samples, 10, 0.3, seed=2)
    for c, d in zip(copies, again):
        assert np.array_equal(c["points"], d["points"])  # drawn once, the same every run
        src = samples[int(c["T_cam_part"][0, 0, 0])]  # the sample it copies (its labels untouched)
        assert c["points"].shape == src["points"].shape
        assert 0.6 * len(src["points"]) - 2 <= len(np.unique(c["points"], axis=0)) <= 0.8 * len(src["points"]) + 2
        # Every kept point keeps its own part label.
        for q, label in zip(c["points"][:50], c["part_labels"][:50]):
            j = np.flatnonzero((src["points"] == q).all(1))[0]
            assert src["part_labels"][j] == label
    assert not np.array_equal(copies[0]["points"], samples[0]["points"])


def test_a_training_run_with_occluded_copies_trains_on_more_clouds(samples, tmp_path):
    import dataclasses

    import torch

    from perception.config import TrainConfig
    from perception.train import train
    from tests.perception.conftest import tiny_train

    cfg = dataclasses.replace(tiny_train(tmp_path / "mug.pt", debug=True), occluded_copies=0.25)
    assert train(cfg, samples=samples).steps == 3
    stats = torch.load(tmp_path / "mug.pt", map_location="cpu", weights_only=False)["train_stats"]
    assert stats["num_samples"] == len(samples) and stats["num_clouds"] == len(samples) + round(0.25 * len(samples))
    with pytest.raises(ValueError, match="occluded_copies must be in"):
        TrainConfig(occluded_copies=1.5)
