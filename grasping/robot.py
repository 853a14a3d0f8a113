"""A Franka Panda in PyBullet: joints, TCP pose, position-controlled arm and a force-limited gripper.

The robot lives in a `BulletClient` handed in by the caller (no global pybullet state). The model
is pybullet_data's `franka_panda/panda.urdf`, loaded with a fixed base.

Frames:
- `T_world_base`: the URDF's `panda_link0` (the mounting flange on the table).
- `T_world_hand`: the URDF's `panda_hand` link, which sits on the arm flange (`panda_link8`)
  turned -45 deg about z so that the fingers move along its y axis.
- `T_world_tcp`: the tool centre point, `T_world_hand` translated by `tcp_offset` (0.1034 m,
  Franka's documented flange-to-TCP distance) along the hand's z axis, with the hand's axes:
  z points out of the hand along the approach direction, y is the closing axis (the left finger
  moves towards +y when opening), x = y cross z lies in the finger plane. In this URDF the finger
  pads' inner faces span 0.093 to 0.112 m from the hand origin, so the TCP lies at their centre,
  midway between the fingers.
- Gripper width: distance between the finger pads, the sum of the two finger joint positions,
  0 to 0.08 m.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from sim.bullet import pybullet
import pybullet_data

from sim.geometry import euler_to_matrix, invert_transform, make_transform, quat_to_matrix

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HAND_LINK = "panda_hand"
FINGER_LINKS = ("panda_leftfinger", "panda_rightfinger")
BASE_LINK = "panda_link0"

TCP_OFFSET = 0.1034  # metres from the hand origin along its z axis (Franka's flange-to-TCP value)
MAX_WIDTH = 0.08  # metres, both fingers at their 0.04 m upper limit
# A relaxed, elbow-up pose with the hand pointing down, well inside every joint limit.
HOME_Q = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


def panda_urdf_path() -> str:
    """Path of pybullet_data's Panda URDF (the same file pybullet and the IK read)."""
    return os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")


def hand_to_tcp(tcp_offset: float = TCP_OFFSET) -> np.ndarray:
    """(4, 4) `T_hand_tcp`: a pure translation of `tcp_offset` metres along the hand's z axis."""
    return make_transform(np.eye(3), np.array([0.0, 0.0, tcp_offset]))


@dataclass
class PandaConfig:
    """How the Panda is mounted and driven.

    Forces and friction are chosen so that a 20 N-per-finger grasp with friction 1.0 holds
    objects of a few hundred grams through a lift (Franka's gripper: 70 N continuous).
    """

    # Mounting: the base link's origin on the table and its rotation about world z.
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_yaw: float = 0.0
    urdf_path: str = ""  # empty: pybullet_data's franka_panda/panda.urdf

    # Configurations
    home_q: tuple[float, ...] = HOME_Q
    tcp_offset: float = TCP_OFFSET

    # Arm motors (pybullet POSITION_CONTROL). Forces are the URDF's effort limits in N m.
    arm_forces: tuple[float, ...] = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
    position_gain: float = 0.3
    velocity_gain: float = 1.0

    # Gripper
    finger_force: float = 20.0  # N per finger while closing and holding (the URDF's effort limit)
    finger_speed: float = 0.05  # m/s per finger (Franka Hand: 0.05 m/s)
    finger_lateral_friction: float = 1.0
    finger_spinning_friction: float = 0.002  # resists the object turning about the closing axis
    couple_fingers: bool = True  # gear constraint standing in for the URDF's mimic joint

    def __post_init__(self) -> None:
        if len(self.base_position) != 3:
            raise ValueError(f"base_position must have 3 values. Got {self.base_position}.")
        if len(self.home_q) != 7:
            raise ValueError(f"home_q must have 7 joint values. Got {len(self.home_q)}.")
        if len(self.arm_forces) != 7 or min(self.arm_forces) <= 0:
            raise ValueError(f"arm_forces must be 7 positive values. Got {self.arm_forces}.")
        if not 0.0 <= self.tcp_offset < 0.3:
            raise ValueError(f"tcp_offset must be in [0, 0.3) m. Got {self.tcp_offset}.")
        if self.finger_force <= 0 or self.finger_speed <= 0:
            raise ValueError(
                f"finger_force and finger_speed must be > 0. Got {self.finger_force}, {self.finger_speed}."
            )
        if not 0.0 < self.position_gain <= 1.0:
            raise ValueError(f"position_gain must be in (0, 1]. Got {self.position_gain}.")


class Panda:
    """A fixed-base Franka Panda in a given `BulletClient`.

    Both finger joints are commanded explicitly (pybullet ignores the URDF's `<mimic>` tag);
    with `couple_fingers` a gear constraint also keeps them symmetric, like the real hand's
    mechanical coupling, so closing centres an off-centre object instead of shoving it.

    Args:
        client: a `pybullet_utils.bullet_client.BulletClient`; the caller owns gravity, time step
            and the rest of the scene.
        config: mounting and drive parameters.
    """

    def __init__(self, client, config: PandaConfig | None = None) -> None:
        self.client = client
        self.config = config if config is not None else PandaConfig()
        cfg = self.config
        self.T_world_base = make_transform(euler_to_matrix(np.array([0.0, 0.0, cfg.base_yaw])),
                                           np.asarray(cfg.base_position, dtype=np.float64))
        self.T_hand_tcp = hand_to_tcp(cfg.tcp_offset)
        self.urdf_path = cfg.urdf_path or panda_urdf_path()
        quat = client.getQuaternionFromEuler([0.0, 0.0, cfg.base_yaw])
        self.uid = client.loadURDF(self.urdf_path, list(cfg.base_position), quat, useFixedBase=True)

        # In pybullet a link's index is the index of the joint that has it as child.
        self._joint_index: dict[str, int] = {}
        self._link_index: dict[str, int] = {BASE_LINK: -1}
        for j in range(client.getNumJoints(self.uid)):
            info = client.getJointInfo(self.uid, j)
            self._joint_index[info[1].decode()] = j
            self._link_index[info[12].decode()] = j
        self.arm_joints = np.array([self._joint_index[n] for n in ARM_JOINTS])
        self.finger_joints = np.array([self._joint_index[n] for n in FINGER_JOINTS])
        self.hand_link = self._link_index[HAND_LINK]
        self.finger_links = tuple(self._link_index[n] for n in FINGER_LINKS)
        limits = np.array([client.getJointInfo(self.uid, int(j))[8:10] for j in self.arm_joints])
        self.lower, self.upper = limits[:, 0].copy(), limits[:, 1].copy()  # (7,), (7,) radians

        for link in self.finger_links:
            # Friction anchors stop the slow creep of a held object under pybullet's
            # velocity-level friction model.
            client.changeDynamics(self.uid, link, lateralFriction=cfg.finger_lateral_friction,
                                  spinningFriction=cfg.finger_spinning_friction, frictionAnchor=True)
        self._gear = None
        if cfg.couple_fingers:
            self._gear = client.createConstraint(
                self.uid, self.finger_links[0], self.uid, self.finger_links[1],
                jointType=pybullet.JOINT_GEAR, jointAxis=[1, 0, 0],
                parentFramePosition=[0, 0, 0], childFramePosition=[0, 0, 0])
            # Ratio -1 with the two joint axes opposed (+y, -y) keeps q1 = q2. The force cap
            # leaves the position motors in charge and the coupling a soft correction.
            client.changeConstraint(self._gear, gearRatio=-1, erp=0.1, maxForce=50)
        self._width_target = MAX_WIDTH
        self._finger_force = cfg.finger_force
        self.reset()

    # ----------------------------------------------------------------------------------------
    # State

    def reset(self, q: np.ndarray | None = None, width: float = MAX_WIDTH) -> None:
        """Teleport the arm to `q` (7,) (default: home) and the fingers to `width`, and hold there."""
        q = np.asarray(self.config.home_q if q is None else q, dtype=np.float64)
        if q.shape != (7,):
            raise ValueError(f"q must be (7,). Got {q.shape}.")
        for j, qj in zip(self.arm_joints, q):
            self.client.resetJointState(self.uid, int(j), float(qj), 0.0)
        half = float(np.clip(width, 0.0, MAX_WIDTH)) / 2
        for j in self.finger_joints:
            self.client.resetJointState(self.uid, int(j), half, 0.0)
        self.command_arm(q)
        self.command_gripper(width)

    @property
    def home_q(self) -> np.ndarray:
        return np.asarray(self.config.home_q, dtype=np.float64)

    def joint_positions(self) -> np.ndarray:
        """(7,) arm joint positions, radians."""
        states = self.client.getJointStates(self.uid, self.arm_joints.tolist())
        return np.array([s[0] for s in states])

    def joint_velocities(self) -> np.ndarray:
        """(7,) arm joint velocities, rad/s."""
        states = self.client.getJointStates(self.uid, self.arm_joints.tolist())
        return np.array([s[1] for s in states])

    def finger_positions(self) -> np.ndarray:
        """(2,) finger joint positions (metres from the closed position, each 0..0.04)."""
        states = self.client.getJointStates(self.uid, self.finger_joints.tolist())
        return np.array([s[0] for s in states])

    def width(self) -> float:
        """Current distance between the finger pads, metres."""
        return float(self.finger_positions().sum())

    def link_pose(self, link: int) -> np.ndarray:
        """(4, 4) `T_world_link` of a link index (-1: the base), in the URDF link frame."""
        if link == -1:
            # pybullet reports the base's centre of mass; undo the URDF's inertial offset.
            pos, quat = self.client.getBasePositionAndOrientation(self.uid)
            T_world_com = make_transform(quat_to_matrix(np.array(quat)), np.array(pos))
            local_pos, local_quat = self.client.getDynamicsInfo(self.uid, -1)[3:5]
            T_link_com = make_transform(quat_to_matrix(np.array(local_quat)), np.array(local_pos))
            return T_world_com @ invert_transform(T_link_com)
        else:
            # Indices 4, 5 are the URDF link frame; 0, 1 would be the inertial frame.
            state = self.client.getLinkState(self.uid, link, computeForwardKinematics=True)
            pos, quat = state[4], state[5]
        return make_transform(quat_to_matrix(np.array(quat)), np.array(pos))

    def link_index(self, name: str) -> int:
        """pybullet link index of a URDF link name."""
        return self._link_index[name]

    def T_world_hand(self) -> np.ndarray:
        """(4, 4) pose of the `panda_hand` link."""
        return self.link_pose(self.hand_link)

    def T_world_tcp(self) -> np.ndarray:
        """(4, 4) pose of the tool centre point (see the module docstring)."""
        return self.T_world_hand() @ self.T_hand_tcp

    # ----------------------------------------------------------------------------------------
    # Commands (they take effect on the next `stepSimulation`; nothing here steps)

    def command_arm(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        """Position-control the arm towards `q` (7,), with optional feed-forward velocity `qd` (7,)."""
        q = np.asarray(q, dtype=np.float64)
        qd = np.zeros(7) if qd is None else np.asarray(qd, dtype=np.float64)
        self.client.setJointMotorControlArray(
            self.uid, self.arm_joints.tolist(), pybullet.POSITION_CONTROL,
            targetPositions=q.tolist(), targetVelocities=qd.tolist(),
            forces=list(self.config.arm_forces),
            positionGains=[self.config.position_gain] * 7,
            velocityGains=[self.config.velocity_gain] * 7)

    def command_gripper(self, width: float, force: float | None = None) -> None:
        """Drive both fingers towards `width` (metres between pads), each pushing at most `force` N.

        Closing is force-limited because a position motor whose target lies inside the object
        pushes with exactly its force cap once the pads touch.
        """
        self._width_target = float(np.clip(width, 0.0, MAX_WIDTH))
        self._finger_force = float(self.config.finger_force if force is None else force)
        for j in self.finger_joints:
            self.client.setJointMotorControl2(
                self.uid, int(j), pybullet.POSITION_CONTROL, targetPosition=self._width_target / 2,
                force=self._finger_force, maxVelocity=self.config.finger_speed)

    def open_gripper(self, width: float = MAX_WIDTH) -> None:
        self.command_gripper(width)

    def close_gripper(self, force: float | None = None) -> None:
        """Command both fingers fully closed with the force cap; they stop on whatever is between."""
        self.command_gripper(0.0, force)

    # ----------------------------------------------------------------------------------------
    # Contacts

    def finger_contacts(self, body: int, link: int | None = None) -> tuple[bool, bool]:
        """Whether the (left, right) finger touches `body` (optionally only its `link`)."""
        out = []
        for finger in self.finger_links:
            kwargs = {} if link is None else {"linkIndexB": link}
            pts = self.client.getContactPoints(bodyA=self.uid, bodyB=body, linkIndexA=finger, **kwargs)
            out.append(len(pts) > 0)
        return out[0], out[1]

    def grasped(self, body: int, link: int | None = None, min_width: float = 0.002) -> bool:
        """Both fingers touch `body` and the gripper has not closed to (nearly) nothing."""
        left, right = self.finger_contacts(body, link)
        return left and right and self.width() > min_width

    def links_in_contact(self, body: int) -> set[int]:
        """Indices of robot links touching `body` (-1 is the base)."""
        return {pt[3] for pt in self.client.getContactPoints(bodyA=self.uid, bodyB=body)}
