"""Value types: validation, the symmetric-grasp twin, JSON-ready episode results."""
from __future__ import annotations

import json

import numpy as np
import pytest

from grasping.types import EpisodeResult, Grasp, Phase, PhaseKind, Reason
from tests.grasping.helpers import top_down


def test_types_validate_and_serialise():
    with pytest.raises(ValueError, match="4, 4"):
        Grasp(np.eye(3), 0.05)
    with pytest.raises(ValueError, match="needs a width"):
        Phase("open", PhaseKind.OPEN)
    g = Grasp(top_down([0.5, 0.0, 0.1]), 0.06)
    T2 = g.flipped().flipped().T_world_tcp
    np.testing.assert_allclose(T2, g.T_world_tcp)
    np.testing.assert_allclose(g.flipped().T_world_tcp[:3, 2], g.T_world_tcp[:3, 2])  # same approach
    r = EpisodeResult(False, Reason.SLIP, seed=3, timings={"sim": 1.5}, detail="lift")
    assert json.loads(json.dumps(r.to_dict()))["reason"] == "slip"
