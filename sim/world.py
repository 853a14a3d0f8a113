"""The simulated world: a BulletClient of its own with a table and the object instances on it.

World frame: z up, origin at the centre of the table top, +x away from the robot side
(the robot, when there is one, stands at negative x). No global pybullet state is used.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.bullet import new_client, pybullet
from sim.categories import Instance, get_category
from sim.friction import JOINT_FRICTION, JointFriction, friction_cap, gravity_torque
from sim.geometry import make_transform, matrix_to_quat, quat_to_matrix, transform_points


@dataclass(frozen=True)
class WorldConfig:
    """Table geometry and the region and orientations in which objects are placed.

    Object positions are drawn uniformly from [x_range] x [y_range] on the table top; the yaw about
    world z from [yaw_range] (radians); joint states uniformly within each joint's limits.
    """

    table_size: tuple[float, float, float] = (1.4, 1.0, 0.05)
    x_range: tuple[float, float] = (0.0, 0.2)
    y_range: tuple[float, float] = (-0.2, 0.2)
    yaw_range: tuple[float, float] = (-np.pi, np.pi)
    time_step: float = 1.0 / 240.0
    gravity: float = -9.81
    # Joint friction per category (sim.friction); False leaves every joint free.
    joint_friction: bool = True

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "yaw_range"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} must be (low, high) with low <= high. Got {(lo, hi)}.")


@dataclass
class ObjectBody:
    """An Instance loaded into a world: its body id and the link index of every part."""

    instance: Instance
    body_id: int
    part_links: tuple[int, ...]  # PyBullet link index per part; -1 is the base
    joint_ids: tuple[int, ...]  # PyBullet joint index per category joint
    friction: np.ndarray | None = None  # (J,) friction caps in force (N m or N), None: free joints


class World:
    """Owns one BulletClient (DIRECT by default), the table and the objects on it.

    `object` is the primary object (the one `load_object` put there); `objects` lists every object
    in the world, primary first. Per-object methods act on the primary object unless `obj` names
    another, so single-object code reads as before and scenes of several objects (sim.scene) reuse
    the same methods.
    """

    def __init__(self, config: WorldConfig = WorldConfig(), gui: bool = False):
        self.config = config
        self.client = new_client(gui)
        self.client.setTimeStep(config.time_step)
        self.client.setGravity(0.0, 0.0, config.gravity)
        self.table_id = self._create_table()
        self.object: ObjectBody | None = None
        self.objects: list[ObjectBody] = []

    def _create_table(self) -> int:
        half = np.asarray(self.config.table_size) / 2
        c = self.client
        col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half.tolist())
        vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half.tolist(), rgbaColor=[0.55, 0.42, 0.3, 1.0])
        table = c.createMultiBody(0.0, col, vis, basePosition=[0.0, 0.0, -half[2]])
        c.changeDynamics(table, -1, lateralFriction=1.0)
        return table

    def close(self) -> None:
        self.client.disconnect()

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Object loading and placement -------------------------------------------------------------

    def load_object(self, instance: Instance, fixed_base: bool = False) -> ObjectBody:
        """Load `instance`'s URDF, replacing every previous object, in its rest state at the origin."""
        self.clear_objects()
        self.object = self.add_object(instance, fixed_base)
        return self.object

    def clear_objects(self) -> None:
        """Remove every object from the world."""
        for obj in self.objects:
            self.client.removeBody(obj.body_id)
        self.objects = []
        self.object = None

    def remove_object(self, obj: ObjectBody) -> None:
        """Remove one object; removing the primary one leaves the next in line primary."""
        self.client.removeBody(obj.body_id)
        self.objects = [o for o in self.objects if o is not obj]
        if self.object is obj:
            self.object = self.objects[0] if self.objects else None

    def add_object(self, instance: Instance, fixed_base: bool = False) -> ObjectBody:
        """Load `instance`'s URDF beside the objects already there, in its rest state at the origin.

        The first object added becomes the primary one (`self.object`).
        """
        c = self.client
        try:
            body = c.loadURDF(
                str(instance.urdf_path),
                useFixedBase=fixed_base,
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_MAINTAIN_LINK_ORDER,
            )
        except pybullet.error as exc:
            raise ValueError(f"pybullet cannot load {instance.urdf_path}: {exc}") from None
        link_by_name = {c.getBodyInfo(body)[0].decode(): -1}
        joint_by_name = {}
        for j in range(c.getNumJoints(body)):
            info = c.getJointInfo(body, j)
            link_by_name[info[12].decode()] = j
            joint_by_name[info[1].decode()] = j
        missing = [n for n in instance.part_link_names if n not in link_by_name]
        missing += [n for n in instance.joint_names if n not in joint_by_name]
        if missing:
            raise ValueError(f"{instance.urdf_path}: links or joints {missing} named by the instance are not in the URDF")
        part_links = tuple(link_by_name[n] for n in instance.part_link_names)
        joint_ids = tuple(joint_by_name[n] for n in instance.joint_names)
        for j in joint_ids:  # free joints: no default velocity motors holding them
            c.setJointMotorControl2(body, j, pybullet.VELOCITY_CONTROL, force=0.0)
        obj = ObjectBody(instance, body, part_links, joint_ids)
        self.objects.append(obj)
        if self.object is None:
            self.object = obj
        rule = JOINT_FRICTION.get(instance.category)
        if self.config.joint_friction and rule is not None and joint_ids:
            self.set_joint_friction(self.joint_friction_caps(rule, obj), obj)
        return obj

    def joint_friction_caps(self, rule: JointFriction, obj: ObjectBody | None = None) -> np.ndarray:
        """(J,) friction caps (N m or N) of the loaded object's joints by `rule` (sim.friction).

        Gravity loads are measured upright at the origin with the other joints at rest; the object's
        pose and joint states are restored afterwards.
        """
        obj = self._require_object(obj)
        c, inst = self.client, obj.instance
        T0, q0 = self.object_pose(obj), self.joint_states(obj)
        self.set_object_pose(np.eye(4), obj)
        limits = inst.joint_limits.reshape(-1, 2)
        root_mass = c.getDynamicsInfo(obj.body_id, -1)[0]
        caps = []
        for j, link in enumerate(obj.joint_ids):
            mass = c.getDynamicsInfo(obj.body_id, link)[0]
            torques = []
            for s in np.linspace(limits[j, 0], limits[j, 1], rule.range_samples):
                states = np.zeros(len(obj.joint_ids))
                states[j] = s
                self.set_joint_states(states, obj)
                axis, origin = self.joint_params(obj)[0][j], self.joint_params(obj)[1][j]
                com = np.asarray(c.getLinkState(obj.body_id, link, computeForwardKinematics=True)[0])
                torques.append(gravity_torque(mass, com, axis, origin))
            self.set_joint_states(np.zeros(len(obj.joint_ids)), obj)
            axis, origin = self.joint_params(obj)[0][j], self.joint_params(obj)[1][j]
            root_torque = gravity_torque(root_mass, np.zeros(3), axis, origin)
            caps.append(friction_cap(rule, inst.joint_types[j], mass, np.asarray(torques), root_torque))
        self.set_joint_states(q0, obj)
        self.set_object_pose(T0, obj)
        return np.asarray(caps, dtype=np.float64)

    def set_joint_friction(self, caps: np.ndarray, obj: ObjectBody | None = None) -> None:
        """Coulomb friction on every object joint: a zero-velocity motor capped at `caps` (J,) N m or N."""
        obj = self._require_object(obj)
        caps = np.asarray(caps, dtype=np.float64).reshape(-1)
        if caps.shape[0] != len(obj.joint_ids) or (caps < 0).any():
            raise ValueError(f"expected {len(obj.joint_ids)} caps >= 0. Got {caps.tolist()}.")
        for j, cap in zip(obj.joint_ids, caps):
            self.client.setJointMotorControl2(obj.body_id, j, pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
                                              force=float(cap))
        obj.friction = caps.copy()

    def _require_object(self, obj: ObjectBody | None = None) -> ObjectBody:
        if obj is not None:
            return obj
        if self.object is None:
            raise RuntimeError("no object loaded: call World.load_object first")
        return self.object

    def set_joint_states(self, states: np.ndarray, obj: ObjectBody | None = None) -> None:
        obj = self._require_object(obj)
        states = np.asarray(states, dtype=np.float64).reshape(-1)
        if states.shape[0] != len(obj.joint_ids):
            raise ValueError(f"expected {len(obj.joint_ids)} joint states. Got {states.shape[0]}.")
        for j, s in zip(obj.joint_ids, states):
            self.client.resetJointState(obj.body_id, j, float(s), 0.0)

    def joint_states(self, obj: ObjectBody | None = None) -> np.ndarray:
        """(J,) current joint states of the object (radians or metres)."""
        obj = self._require_object(obj)
        return np.array([self.client.getJointState(obj.body_id, j)[0] for j in obj.joint_ids])

    def set_object_pose(self, T_world_obj: np.ndarray, obj: ObjectBody | None = None) -> None:
        obj = self._require_object(obj)
        self.client.resetBasePositionAndOrientation(
            obj.body_id, T_world_obj[:3, 3].tolist(), matrix_to_quat(T_world_obj[:3, :3]).tolist()
        )
        self.client.resetBaseVelocity(obj.body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def object_pose(self, obj: ObjectBody | None = None) -> np.ndarray:
        """(4, 4) T_world_obj: the canonical frame of the loaded object."""
        obj = self._require_object(obj)
        pos, quat = self.client.getBasePositionAndOrientation(obj.body_id)
        return make_transform(quat_to_matrix(np.asarray(quat)), np.asarray(pos))

    def place_object_randomly(self, rng: np.random.Generator, joint_states: np.ndarray | None = None,
                              obj: ObjectBody | None = None) -> np.ndarray:
        """Random tabletop pose (resting on the table) and joint states; returns T_world_obj."""
        obj = self._require_object(obj)
        cfg = self.config
        if joint_states is None:
            limits = obj.instance.joint_limits.reshape(-1, 2)
            joint_states = rng.uniform(limits[:, 0], limits[:, 1])
        self.set_joint_states(joint_states, obj)
        yaw = rng.uniform(*cfg.yaw_range)
        xy = np.array([rng.uniform(*cfg.x_range), rng.uniform(*cfg.y_range)])
        return self.rest_on_table(xy, yaw, obj)

    def rest_on_table(self, xy: np.ndarray, yaw: float, obj: ObjectBody | None = None) -> np.ndarray:
        """Put the object upright at table position `xy` with `yaw`, its lowest point on the table."""
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T = make_transform(R, np.array([xy[0], xy[1], 0.0]))
        self.set_object_pose(T, obj)
        lowest = self.object_aabb(obj)[0][2]
        T[2, 3] -= lowest - 1e-4
        self.set_object_pose(T, obj)
        return T

    def slide_on_table(self, xy: np.ndarray, yaw: float, obj: ObjectBody | None = None) -> np.ndarray:
        """Move the resting object to table position `xy` (2,) and turn it by `yaw` about the
        vertical, keeping its height, tilt and joint states: a nudge along the table. Unlike
        `rest_on_table` it never lifts the object: re-rested by its bounding box, which lies about
        3 mm below the contact, a laptop fell back that far and the jolt shut its lid by up to 5 deg.
        Returns the new T_world_obj."""
        T = self.object_pose(obj)
        c, s = np.cos(yaw), np.sin(yaw)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T[:3, :3] = turn @ T[:3, :3]
        T[:2, 3] = np.asarray(xy, dtype=np.float64)
        self.set_object_pose(T, obj)
        return T

    def object_aabb(self, obj: ObjectBody | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World-frame AABB (min (3,), max (3,)) over all links of the object."""
        obj = self._require_object(obj)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for link in range(-1, self.client.getNumJoints(obj.body_id)):
            a, b = self.client.getAABB(obj.body_id, link)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        return lo, hi

    # Ground truth -----------------------------------------------------------------------------

    def link_poses(self, obj: ObjectBody | None = None) -> np.ndarray:
        """(P, 4, 4) T_world_link of every part's URDF link frame."""
        obj = self._require_object(obj)
        poses = []
        for link in obj.part_links:
            if link < 0:
                poses.append(self.object_pose(obj))
                continue
            state = self.client.getLinkState(obj.body_id, link, computeForwardKinematics=True)
            poses.append(make_transform(quat_to_matrix(np.asarray(state[5])), np.asarray(state[4])))
        return np.stack(poses)

    def part_poses(self, obj: ObjectBody | None = None) -> np.ndarray:
        """(P, 4, 4) T_world_part: the pose of each part's box frame (see sim.categories.spec)."""
        obj = self._require_object(obj)
        return self.link_poses(obj) @ obj.instance.T_link_part

    def joint_params(self, obj: ObjectBody | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World-frame joint axes (J, 3), origins (J, 3) and states (J,).

        A child link frame sits on its joint axis at the joint origin and the axis is fixed in
        that frame, so both follow from the child link's pose.
        """
        obj = self._require_object(obj)
        inst = obj.instance
        T_world_link = self.link_poses(obj)
        axes, origins = [], []
        for j in range(len(inst.joint_names)):
            child_part = _child_part_of_joint(inst, j)
            T = T_world_link[child_part]
            axes.append(T[:3, :3] @ inst.joint_axes[j])
            origins.append(T[:3, 3].copy())
        shape = (len(inst.joint_names), 3)
        return (
            np.asarray(axes, dtype=np.float64).reshape(shape),
            np.asarray(origins, dtype=np.float64).reshape(shape),
            self.joint_states(obj),
        )

    def points_in_object_frame(self, points_world: np.ndarray, obj: ObjectBody | None = None) -> np.ndarray:
        """Map (N, 3) world points into the object's canonical frame."""
        T = self.object_pose(obj)
        return transform_points(np.linalg.inv(T), points_world)


def _child_part_of_joint(instance: Instance, joint: int) -> int:
    return get_category(instance.category).joints[joint].child
