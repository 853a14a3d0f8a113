"""Scene helpers for the grasping tests: a table, the Panda on it, boxes, top-down poses."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from grasping.robot import Panda, PandaConfig
from sim.geometry import euler_to_matrix, make_transform

TABLE_HALF_EXTENTS = (0.4, 0.5, 0.2)  # top at z = 0, front edge at x = 0.1 under the robot's reach


@dataclass
class Scene:
    client: bullet_client.BulletClient
    table: int
    robot: Panda

    def add_box(self, size: float, xy: tuple[float, float], mass: float = 0.1, yaw: float = 0.0) -> int:
        """A cube of edge `size` resting on the table at `xy`, friction 1.0."""
        h = size / 2
        shape = self.client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[h, h, h])
        quat = self.client.getQuaternionFromEuler([0.0, 0.0, yaw])
        body = self.client.createMultiBody(mass, shape, -1, [xy[0], xy[1], h], quat)
        self.client.changeDynamics(body, -1, lateralFriction=1.0)
        return body

    def body_position(self, body: int) -> np.ndarray:
        return np.array(self.client.getBasePositionAndOrientation(body)[0])


def make_scene(robot_config: PandaConfig | None = None) -> Scene:
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    client.setGravity(0.0, 0.0, -9.81)
    client.setPhysicsEngineParameter(fixedTimeStep=1.0 / 240.0, numSolverIterations=100)
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(TABLE_HALF_EXTENTS))
    table = client.createMultiBody(0.0, shape, -1, [0.5, 0.0, -TABLE_HALF_EXTENTS[2]])
    client.changeDynamics(table, -1, lateralFriction=1.0)
    return Scene(client, table, Panda(client, robot_config))


def top_down(position, yaw: float = 0.0) -> np.ndarray:
    """T_world_tcp pointing straight down (TCP z = -world z), fingers closing along world y turned by yaw."""
    R_down = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    return make_transform(euler_to_matrix(np.array([0.0, 0.0, yaw])) @ R_down, np.asarray(position, float))
