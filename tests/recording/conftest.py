"""Fixtures for the recording tests."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from tests.recording.synthetic import make_sample


@pytest.fixture
def sample_factory() -> Callable[[int], dict]:
    """Deterministic samples: `sample_factory(i)` is the same dict for the same i."""
    return lambda i: make_sample(np.random.default_rng(i))
