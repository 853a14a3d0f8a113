"""The links' collision hulls: exact against PyBullet's own collision test, and what the table
check makes of them."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.arm_hulls import ARM_LINKS, link_hulls, lowest_hull_z
from grasping.feasibility import ArmModel, arm_height, path_clear
from grasping.plan_types import PlannerConfig
from grasping.robot import panda_urdf_path
from sim.bullet import pybullet
from sim.geometry import euler_to_matrix, make_transform

# Found by search: the forearm and wrist centre lines stay 9.5 cm above the table while the
# wrist housing (panda_link6) reaches 2.7 cm into it.
HOUSING_DOWN = np.array([1.78, -1.54, 2.14, -2.13, 0.03, 0.22, 1.25])


def bullet_lowest(q: np.ndarray) -> np.ndarray:
    """(K, 7) -> (K, 7): PyBullet's distance from each arm link to a plane far below, as a z."""
    client = pybullet.connect(pybullet.DIRECT)
    try:
        robot = pybullet.loadURDF(panda_urdf_path(), [0, 0, 0], useFixedBase=True, physicsClientId=client)
        plane = pybullet.createMultiBody(0, pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client),
                                         basePosition=[0, 0, -2.0], physicsClientId=client)
        out = np.zeros((len(q), len(ARM_LINKS)))
        for k, qk in enumerate(q):
            for j, v in enumerate(qk):
                pybullet.resetJointState(robot, j, v, physicsClientId=client)
            for link in range(len(ARM_LINKS)):  # link index j is panda_link{j+1}
                points = pybullet.getClosestPoints(robot, plane, 5.0, linkIndexA=link, physicsClientId=client)
                out[k, link] = min(p[8] for p in points) - 2.0
        return out
    finally:
        pybullet.disconnect(client)


def test_the_hulls_give_pybullets_lowest_point_of_every_link(ik):
    rng = np.random.default_rng(3)
    q = np.concatenate([rng.uniform(ik.lower, ik.upper, size=(12, 7)), HOUSING_DOWN[None]])
    hulls = link_hulls(ik.urdf_path)
    frames = ArmModel(ik)._link_frames(q, ARM_LINKS)
    ours = np.stack([lowest_hull_z([T], [hulls[n]]) for T, n in zip(frames, ARM_LINKS)], axis=1)
    # PyBullet keeps a 1 mm collision margin around each convex hull (and its own GJK tolerance).
    np.testing.assert_allclose(ours - bullet_lowest(q), 0.001, atol=1e-4)


def test_lowest_hull_z_is_the_lowest_transformed_vertex_float64():
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * 0.1
    R = euler_to_matrix(np.array([np.pi / 4, 0.0, 0.0]))  # an edge points down: 0.1 * sqrt(2) below the centre
    T = np.stack([make_transform(R, np.array([0.0, 0.0, 0.5])), make_transform(np.eye(3), np.array([1.0, 2.0, 0.3]))])
    np.testing.assert_allclose(lowest_hull_z([T], [cube]), [0.5 - 0.1 * np.sqrt(2.0), 0.2], atol=1e-15)
    # Several links: the lowest of them per configuration.
    high = T.copy()
    high[:, 2, 3] += 1.0
    np.testing.assert_allclose(lowest_hull_z([high, T], [cube, cube]), lowest_hull_z([T], [cube]), atol=0)


def test_a_housing_in_the_table_fails_the_path_the_centre_lines_pass(ik):
    kin = ArmModel(ik)
    path = np.stack([HOUSING_DOWN, HOUSING_DOWN])
    arm, wrist = arm_height(kin, path)
    config = PlannerConfig()
    assert arm.min() > config.arm_clearance + 0.02 and wrist.min() > config.arm_clearance + 0.02
    assert kin.lowest_link_z(path).min() < -0.02
    assert not path_clear(kin, path, config)
    # Raised 4 cm with its mounting, the same posture clears the table.
    raised = ArmModel(ik, T_world_base=make_transform(np.eye(3), np.array([0.0, 0.0, 0.04])))
    assert path_clear(raised, path, config)


def test_a_link_without_a_mesh_file_is_named(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text('<robot name="a"><link name="panda_link1"><collision><geometry>'
                    '<mesh filename="package://meshes/gone.obj"/></geometry></collision></link></robot>')
    with pytest.raises(ValueError, match="panda_link1.*gone.obj"):
        link_hulls(str(urdf), ("panda_link1",))
    with pytest.raises(ValueError, match="no link named 'panda_link2'"):
        link_hulls(str(urdf), ("panda_link2",))


def test_a_path_may_leave_a_low_start_but_never_touch_the_table(ik):
    # Mounted so that the housing's lowest point is 7 mm above the table: inside the 1 cm
    # clearance, where a pull can end, and above the 5 mm floor.
    kin = ArmModel(ik)
    low = float(kin.lowest_link_z(HOUSING_DOWN[None])[0])
    mounted = ArmModel(ik, T_world_base=make_transform(np.eye(3), np.array([0.0, 0.0, 0.007 - low])))
    config = PlannerConfig()
    up = HOUSING_DOWN + np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # the shoulder lifts it
    assert mounted.lowest_link_z(up[None])[0] > 0.05
    away = np.linspace(HOUSING_DOWN, up, 8)
    assert path_clear(mounted, away, config) and path_clear(mounted, away[::-1], config)
    # Through the low posture but starting and ending high: held to the clearance.
    assert not path_clear(mounted, np.concatenate([away[::-1], away]), config)
    # 3 mm above the table, the posture may be left but not reached.
    close = ArmModel(ik, T_world_base=make_transform(np.eye(3), np.array([0.0, 0.0, 0.003 - low])))
    assert path_clear(close, away, config) and not path_clear(close, away[::-1], config)
    # A path from there that goes lower still is refused.
    lower = np.linspace(HOUSING_DOWN, HOUSING_DOWN - np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]), 4)
    assert close.lowest_link_z(lower)[-1] < 0.0 and not path_clear(close, lower, config)
