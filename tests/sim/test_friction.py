"""Joint friction: a joint left alone keeps its state; a torque or force above the cap moves it."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.bullet import pybullet
from sim.categories import build_instance
from sim.friction import JOINT_FRICTION, JointFriction, friction_cap, gravity_torque
from sim.world import World, WorldConfig

TEST_ID = 1_000_003
HOLD_SECONDS = 2.0


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("friction-instances")


def _world(category: str, cache: Path, friction: bool = True) -> World:
    world = World(WorldConfig(joint_friction=friction))
    world.load_object(build_instance(category, TEST_ID, cache))
    return world


def _steps(world: World, seconds: float) -> int:
    return int(round(seconds / world.config.time_step))


def test_gravity_torque_is_weight_times_lever():
    # 2 kg, 0.3 m out from a horizontal hinge: 2 * 9.81 * 0.3; on the vertical axis gravity has no torque.
    assert gravity_torque(2.0, np.array([0.3, 0.0, 0.1]), np.array([0.0, 1.0, 0.0]), np.zeros(3)) == pytest.approx(5.886)
    assert gravity_torque(2.0, np.array([0.3, 0.0, 0.1]), np.array([0.0, 0.0, 1.0]), np.zeros(3)) == pytest.approx(0.0)


def test_friction_cap_rules():
    rule = JointFriction(hold_factor=1.5, minimum=0.1)
    assert friction_cap(rule, "revolute", 1.0, np.array([0.2, 1.0, 0.5]), 0.0) == pytest.approx(1.5)
    assert friction_cap(rule, "revolute", 1.0, np.array([0.01, 0.02]), 0.0) == pytest.approx(0.1)  # the minimum
    assert friction_cap(rule, "prismatic", 2.0, np.zeros(1), 0.0) == pytest.approx(1.5 * 2.0 * 9.81)
    guarded = JointFriction(hold_factor=2.0, tip_guard=True)
    # Held at 2 x 1.0 N m, but tipping the root (1.0 N m of its own) starts at 0.5 * (1 + 1).
    assert friction_cap(guarded, "revolute", 1.0, np.array([1.0]), 1.0) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="hold_factor"):
        JointFriction(hold_factor=-1.0)


def test_every_articulated_category_has_friction(cache):
    for category in JOINT_FRICTION:
        with _world(category, cache) as world:
            caps = world.object.friction
            assert caps is not None and caps.shape == (len(world.object.joint_ids),) and (caps > 0).all()


@pytest.mark.parametrize("category,fraction", [("dishwasher", 0.0), ("dishwasher", 0.5), ("laptop", 0.6),
                                               ("drawer", 0.5), ("scissors", 0.7)])
def test_joint_left_alone_holds_its_state(cache, category, fraction):
    with _world(category, cache) as world:
        limits = world.object.instance.joint_limits.reshape(-1, 2)
        states = limits[:, 0] + fraction * (limits[:, 1] - limits[:, 0])
        world.set_joint_states(states)
        world.rest_on_table(np.zeros(2), 0.0)
        for _ in range(_steps(world, HOLD_SECONDS)):
            world.client.stepSimulation()
        drift = np.abs(world.joint_states() - states)
        tolerance = np.where(np.asarray(world.object.instance.joint_types) == "revolute", 0.01, 0.002)
        assert (drift < tolerance).all(), drift


def test_without_friction_the_door_falls_open(cache):
    # Why friction is needed: a free bottom-hinged door left ajar does not stay where it was left.
    with _world("dishwasher", cache, friction=False) as world:
        world.set_joint_states(np.array([0.3]))
        world.rest_on_table(np.zeros(2), 0.0)
        for _ in range(_steps(world, HOLD_SECONDS)):
            world.client.stepSimulation()
        assert world.joint_states()[0] > 0.45


@pytest.mark.parametrize("category", ["dishwasher", "drawer"])
def test_load_above_the_cap_moves_the_joint(cache, category):
    with _world(category, cache) as world:
        obj, c = world.object, world.client
        world.set_object_pose(np.eye(4))
        world.set_joint_states(np.zeros(len(obj.joint_ids)) + (0.3 if category == "dishwasher" else 0.05))
        start = world.joint_states()
        # Fix the root, so the load moves the joint rather than the object.
        c.createConstraint(obj.body_id, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                           world.object_pose()[:3, 3].tolist())
        axis = world.joint_params()[0][0]
        load = 1.5 * obj.friction[0] * axis
        for _ in range(_steps(world, 0.5)):
            if category == "dishwasher":  # torque about the hinge, against the door opening
                c.applyExternalTorque(obj.body_id, obj.joint_ids[0], (-load).tolist(), pybullet.WORLD_FRAME)
            else:  # pull the drawer out along its slide
                pos = c.getLinkState(obj.body_id, obj.joint_ids[0])[0]
                c.applyExternalForce(obj.body_id, obj.joint_ids[0], load.tolist(), pos, pybullet.WORLD_FRAME)
            c.stepSimulation()
        moved = world.joint_states()[0] - start[0]
        if category == "dishwasher":
            assert moved < -0.05  # pushed shut against friction (and gravity, which would open it)
        else:
            assert moved > 0.01
