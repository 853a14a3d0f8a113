"""`World.slide_on_table`: a nudge moves the object along the table and turns it about the
vertical, keeping its height, tilt and joint states."""
from __future__ import annotations

import numpy as np
import pytest

from sim.categories import build_instance
from sim.geometry import axis_angle_to_matrix, make_transform
from sim.world import World

TEST_ID = 1_000_003


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("slide-instances")


def test_a_slide_keeps_height_tilt_and_joint_states(cache):
    with World() as world:
        world.load_object(build_instance("laptop", TEST_ID, cache))
        world.set_joint_states(np.array([0.4]))
        # A tilted pose (a laptop on its side rests so): the slide must not stand it up.
        tilt = axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), 0.3)
        world.set_object_pose(make_transform(tilt, np.array([0.5, 0.1, 0.2])))
        T0 = world.object_pose()
        T = world.slide_on_table(np.array([0.53, 0.08]), 0.05)
        T1 = world.object_pose()
        np.testing.assert_allclose(T1, T, atol=1e-6)
        np.testing.assert_allclose(T1[:2, 3], [0.53, 0.08], atol=1e-9)
        assert T1[2, 3] == pytest.approx(T0[2, 3], abs=1e-9)
        turn = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), 0.05)
        np.testing.assert_allclose(T1[:3, :3], turn @ T0[:3, :3], atol=1e-6)
        np.testing.assert_allclose(world.joint_states(), [0.4], atol=1e-9)


def test_a_slide_back_returns_the_pose(cache):
    with World() as world:
        world.load_object(build_instance("laptop", TEST_ID, cache))
        T0 = world.rest_on_table(np.array([0.5, 0.0]), 0.7)
        world.slide_on_table(np.array([0.47, 0.02]), -0.08)
        world.slide_on_table(T0[:2, 3], 0.08)
        np.testing.assert_allclose(world.object_pose(), T0, atol=1e-6)
