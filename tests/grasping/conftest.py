"""Fixtures for the grasping tests."""
from __future__ import annotations

import pytest

from grasping.ik import PandaIK
from tests.grasping.helpers import make_scene


@pytest.fixture(scope="session")
def ik() -> PandaIK:
    return PandaIK()


@pytest.fixture
def scene():
    s = make_scene()
    yield s
    s.client.disconnect()
