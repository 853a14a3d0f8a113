"""The estimator refuses clouds it cannot mean: wrong units, degenerate or non-finite points."""
from __future__ import annotations

import numpy as np
import pytest

from perception.estimator import Flow6DEstimator
from perception.processor import check_extent
from sim.categories import CATEGORIES
from tests.perception.synthetic import make_samples


@pytest.fixture(scope="module")
def estimator(tmp_path_factory):
    from perception.train import train
    from tests.perception.conftest import tiny_train

    out = tmp_path_factory.mktemp("ckpt") / "mug.pt"
    train(tiny_train(out, max_steps=1), samples=make_samples(16, seed=0, category="mug", num_points=300))
    return Flow6DEstimator.from_checkpoint(out)


@pytest.fixture(scope="module")
def sample():
    return make_samples(1, seed=3, category="mug", num_points=300)[0]


@pytest.fixture(scope="module")
def cloud(sample):
    return np.asarray(sample["points"], dtype=np.float64)


@pytest.fixture(scope="module")
def estimate(estimator, sample):
    return lambda points: estimator.estimate(points, T_world_cam=sample["T_world_cam"])


def test_metres_pass(estimate, cloud):
    assert estimate(cloud).R.shape[0] == 1


@pytest.mark.parametrize("factor, unit", [(1000.0, "millimetres"), (100.0, "centimetres")])
def test_wrong_units_get_a_unit_hint(estimate, cloud, factor, unit):
    """The issue's row: a cloud in millimetres returned a pose 710 m away."""
    with pytest.raises(ValueError, match=rf"it looks like {unit}( or \w+)?: points must be in metres") as err:
        estimate(cloud * factor)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name, make", [
    ("same point", lambda c: np.repeat(c[:1], 1024, axis=0)),
    ("one line", lambda c: c[:1] + np.linspace(0, 0.1, 500)[:, None] * np.array([[0.3, -0.2, 0.9]])),
])
def test_degenerate_clouds_are_refused(estimate, cloud, name, make):
    with pytest.raises(ValueError, match=f"degenerate: all .* points {'are the same point' if name == 'same point' else 'lie on one line'}"):
        estimate(make(cloud))


def test_non_finite_points_are_refused(estimate, cloud):
    bad = cloud.copy()
    bad[7, 1] = np.nan
    bad[9, 0] = np.inf
    with pytest.raises(ValueError, match=r"NaN or infinite coordinates \(2 of"):
        estimate(bad)


def test_extent_check_accepts_every_category_at_its_own_size():
    rng = np.random.default_rng(0)
    for name, spec in CATEGORIES.items():
        lo, hi = spec.size_m
        for size in (lo, hi, lo * 0.2):  # a partial view may show a fifth of the smallest instance
            box = rng.uniform(-0.5, 0.5, (500, 3)) * size / np.sqrt(3) + np.array([0, 0, 0.8])
            check_extent(box, name)
            with pytest.raises(ValueError, match="millimetres"):
                check_extent(box * 1000, name)
