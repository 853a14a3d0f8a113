"""An episode's scene: the sim World with a Panda on the table, one seeded object and a camera.

World frame (sim.world): z up, table top at z = 0, the robot stands at negative x and looks
towards +x. Placement rules per task:
- pick (rigid, scissors, eyeglasses): any yaw, anywhere in a patch in front of the robot;
- open (laptop, drawer, dishwasher): the object's front (+x canonical) faces the robot (yaw about
  pi with a small random offset), its front at a set distance from the robot base, its joints a
  little open at most.
Everything random comes from `make_rng("episode", category, seed)`, so a seed fixes the scene.
Joint friction (lids stay open, doors shut, drawers in) is the simulator's: `sim.friction`, applied
by `World.load_object`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grasping.robot import Panda, PandaConfig
from sim.camera import Camera, CameraConfig, RenderResult
from sim.categories import RIGID, CategorySpec, Instance, UserObject, build_instance, get_category, instance_ids
from sim.geometry import look_at, transform_points
from sim.scene import ClutterConfig, SceneObject, off_table, place_around
from sim.seeding import make_rng
from sim.world import World, WorldConfig

def default_cache_dir() -> Path:
    """Where episode instances are built: $FLOW6D_OBJECTS, else the user's cache folder
    ($XDG_CACHE_HOME, else ~/.cache, then flow6d/objects), never the working directory."""
    if os.environ.get("FLOW6D_OBJECTS"):
        return Path(os.environ["FLOW6D_OBJECTS"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flow6d" / "objects"


@dataclass(frozen=True)
class SceneConfig:
    """Robot mounting, object placement and camera of an episode (metres, radians, degrees)."""

    # Robot: from x = -0.45 a grid of top-down picks 0.4 to 0.6 m ahead all reach (grasping tests).
    robot_base: tuple[float, float, float] = (-0.45, 0.0, 0.0)
    # Objects are drawn from the test split's first `num_instances` ids (never seen in training).
    split: str = "test"
    num_instances: int = 1000
    # Pick: object centre ranges (world) and any yaw.
    pick_x_range: tuple[float, float] = (0.0, 0.12)
    pick_y_range: tuple[float, float] = (-0.15, 0.15)
    # Open: x of the object's front face (the side facing the robot), y of its centre, the yaw
    # offset from facing the robot exactly, and the initial opening as a fraction of the range.
    open_front_x_range: tuple[float, float] = (0.04, 0.10)
    # Per-category overrides: a laptop's lid edge is reached low and near, then moves away.
    open_front_x_overrides: tuple[tuple[str, tuple[float, float]], ...] = (("laptop", (-0.02, 0.04)),)
    open_y_range: tuple[float, float] = (-0.08, 0.08)
    open_yaw_jitter: float = 0.15
    open_initial_fraction: tuple[float, float] = (0.0, 0.08)
    # Drawers whose handle sits lower than this are not chosen (see _target_joint).
    min_handle_height: float = 0.12
    # Laptop lids start slightly open, so a fingertip can get under the front edge.
    laptop_initial_range: tuple[float, float] = (0.25, 0.45)
    # Eyeglasses start with their temples open (as worn): folded flat they cannot stand upright.
    eyeglasses_initial_range: tuple[float, float] = (1.3, 1.65)
    # Seconds of physics after placement, so the object rests before the first observation.
    settle_time: float = 0.5
    # Camera: looks at the object from above the robot's left shoulder.
    camera: CameraConfig = field(default_factory=CameraConfig)
    # Distance: `camera_distance_per_size` times the object's box diagonal, clipped to the range
    # the estimators were trained on (sim.camera.CameraConfig: 0.45 to 0.9 m).
    camera_distance_per_size: float = 2.5
    camera_distance_range: tuple[float, float] = (0.5, 0.9)
    camera_elevation_deg: float = 50.0
    camera_azimuth_deg: float = 140.0  # from +x world about z: 180 would be straight from the robot
    camera_jitter_deg: float = 5.0
    solver_iterations: int = 150
    cache_dir: str | None = None  # None: default_cache_dir()
    # A user's URDF or mesh as the object of every episode (None: the split's instances).
    user_object: UserObject | None = None
    # Clutter: rigid neighbours, as many as drawn from the range (categories drawn uniformly from
    # `neighbour_categories`, shapes from the same split), placed around the object by
    # `sim.scene.place_around`, off the table space its parts sweep between their joint limits,
    # and, for an open task, off the `front_access` metres in front of it that the hand needs to
    # reach its handle or lid; a third are dropped toppled.
    clutter: tuple[int, int] = (0, 0)  # (fewest, most) neighbours; the count is drawn per episode
    neighbour_categories: tuple[str, ...] = RIGID
    front_access: float = 0.12
    neighbours: ClutterConfig = field(default_factory=lambda: ClutterConfig(x_range=(-0.15, 0.40),
                                                                            y_range=(-0.35, 0.35)))

    def __post_init__(self) -> None:
        if self.settle_time < 0 or not 0 < self.camera_distance_range[0] <= self.camera_distance_range[1]:
            raise ValueError(f"settle_time must be >= 0 and 0 < camera_distance_range low <= high. Got "
                             f"{self.settle_time}, {self.camera_distance_range}.")
        if not 0 <= self.clutter[0] <= self.clutter[1]:
            raise ValueError(f"clutter must be (fewest, most) neighbours with 0 <= fewest <= most. Got {self.clutter}.")
        for name in self.neighbour_categories:
            if get_category(name).articulated:
                raise ValueError(f"neighbour_categories must be rigid categories. Got {name!r}.")
        if self.num_instances < 1:
            raise ValueError(f"num_instances must be >= 1. Got {self.num_instances}.")


@dataclass(frozen=True)
class ObjectEstimate:
    """One object's part poses and joints in the world frame: an estimate moved there by
    `grasping.estimators.to_world`, or the simulator's ground truth (`EpisodeScene.truth`).

    Attributes:
        T_world_part: (P, 4, 4) part box frames. extents: (P, 3) box sizes.
        joint_type: (J,). joint_axis: (J, 3) unit, world. joint_origin: (J, 3) world. joint_state: (J,).
    """

    T_world_part: np.ndarray
    extents: np.ndarray
    joint_type: tuple[str, ...]
    joint_axis: np.ndarray
    joint_origin: np.ndarray
    joint_state: np.ndarray

    @property
    def num_parts(self) -> int:
        return int(self.T_world_part.shape[0])

    def part_corners(self, p: int) -> np.ndarray:
        """(8, 3) world corners of part p's box."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return transform_points(self.T_world_part[p], signs * self.extents[p] / 2)


class EpisodeScene:
    """One episode's world, robot, camera and object; built by `build_scene`.

    Attributes:
        world: the sim World (owns the client). robot: the Panda in it. camera: the depth camera.
        spec, instance: the object's category and instance. task: "pick" or "open".
        T_world_cam: (4, 4) the camera viewpoint (fixed for the episode).
        target_joint: the joint an open task must open (drawer: the seed's drawer), else None.
        rng: the episode's RNG (noise, IK restarts, disturbance), derived from the seed.
        neighbours: the other objects on the table (`SceneConfig.clutter`), as placed.
        prior_obstacles: (M, 3) world obstacle points seen before the episode (a declutter
            overview), added to every observation's own.
    """

    def __init__(self, world: World, robot: Panda, camera: Camera, spec: CategorySpec, instance: Instance,
                 T_world_cam: np.ndarray, target_joint: int | None, rng: np.random.Generator,
                 config: SceneConfig, neighbours: list[SceneObject] | None = None,
                 prior_obstacles: np.ndarray | None = None):
        self.world = world
        self.robot = robot
        self.camera = camera
        self.spec = spec
        self.instance = instance
        self.task = spec.task
        self.T_world_cam = T_world_cam
        self.target_joint = target_joint
        self.rng = rng
        self.config = config
        self.neighbours = list(neighbours or [])
        self.prior_obstacles = np.zeros((0, 3)) if prior_obstacles is None else np.asarray(prior_obstacles)
        self.neighbour_start = [self.world.object_pose(o.body) for o in self.neighbours]

    @property
    def client(self):
        return self.world.client

    @property
    def body_id(self) -> int:
        return self.world.object.body_id

    def close(self) -> None:
        self.world.close()

    def render(self) -> RenderResult:
        return self.camera.render(self.client, self.T_world_cam)

    def truth(self) -> ObjectEstimate:
        axes, origins, states = self.world.joint_params()
        return ObjectEstimate(
            T_world_part=self.world.part_poses(),
            extents=np.asarray(self.instance.part_extents, dtype=np.float64),
            joint_type=tuple(self.instance.joint_types),
            joint_axis=axes, joint_origin=origins, joint_state=states,
        )

    def object_tilt_deg(self) -> float:
        """Angle between the root part's up axis and world z."""
        z = self.world.object_pose()[:3, 2]
        return float(np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0))))

    def object_bottom(self) -> float:
        """Lowest world z of the object (its AABB)."""
        return float(self.world.object_aabb()[0][2])

    def points_world(self, points_cam: np.ndarray) -> np.ndarray:
        return transform_points(self.T_world_cam, points_cam)

    def neighbour_report(self) -> dict[str, float]:
        """How the neighbours fared since the scene was built: how many left the table, and the
        largest horizontal shift (cm) of one that stayed."""
        off, moved = 0, 0.0
        for obj, T0 in zip(self.neighbours, self.neighbour_start):
            if obj.body.body_id not in {o.body_id for o in self.world.objects}:
                continue  # taken off by the caller (a declutter pick)
            if off_table(self.world, obj.body):
                off += 1
                continue
            moved = max(moved, float(np.linalg.norm(self.world.object_pose(obj.body)[:2, 3] - T0[:2, 3])) * 100)
        return {"neighbours": float(len(self.neighbours)), "neighbours_off_table": float(off),
                "neighbours_moved_cm": moved}

    def __enter__(self) -> "EpisodeScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def pick_instance(category: str, rng: np.random.Generator, config: SceneConfig) -> int:
    ids = instance_ids(config.split, config.num_instances)
    return int(ids[int(rng.integers(len(ids)))])


def build_scene(category: str, seed: int, config: SceneConfig | None = None, instance: Instance | None = None
                ) -> EpisodeScene:
    """The scene of episode (`category`, `seed`); raises ValueError for an unknown category.

    Args:
        category: a `sim.categories` name.
        seed: the episode seed; it chooses the instance, pose, joint states, camera jitter.
        config: placement and camera.
        instance: use this instance instead of the seed's or `config.user_object`.
    """
    cfg = config if config is not None else SceneConfig()
    spec = get_category(category)
    rng = make_rng("episode", category, int(seed))
    if instance is None:
        cache = Path(cfg.cache_dir) if cfg.cache_dir is not None else default_cache_dir()
        drawn = pick_instance(category, rng, cfg)  # drawn either way: a user object changes nothing else
        instance = (cfg.user_object.load(category, cache) if cfg.user_object is not None
                    else build_instance(category, drawn, cache))
    world = World(WorldConfig())
    try:
        world.client.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations)
        world.load_object(instance)
        target_joint = _place(world, spec, instance, rng, cfg)
        neighbours = _crowd(world, category, int(seed), cfg) if cfg.clutter[1] else []
        # Open tasks grasp handles fixed to a heavy body: coupled fingers would stop as soon as one
        # touches an off-centre handle, so each finger closes on its own there.
        robot = Panda(world.client, PandaConfig(base_position=cfg.robot_base, couple_fingers=spec.task == "pick"))
        for _ in range(int(round(cfg.settle_time / world.config.time_step))):
            world.client.stepSimulation()
        camera = Camera(cfg.camera)
        T_world_cam = viewpoint(world, rng, cfg)
    except Exception:
        world.close()
        raise
    return EpisodeScene(world, robot, camera, spec, instance, T_world_cam, target_joint, rng, cfg, neighbours)


def sweep_rectangle(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The table rectangle (lo (2,), hi (2,)) the primary object covers with its joints at either
    limit (a door folded down, drawers pulled out), grown by nothing; its joints are restored."""
    states = world.joint_states()
    limits = world.object.instance.joint_limits.reshape(-1, 2)
    lo, hi = world.object_aabb()
    for side in (0, 1):
        world.set_joint_states(limits[:, side])
        a, b = world.object_aabb()
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    world.set_joint_states(states)
    return np.asarray(lo[:2], dtype=np.float64), np.asarray(hi[:2], dtype=np.float64)


def _crowd(world: World, category: str, seed: int, cfg: SceneConfig) -> list[SceneObject]:
    """`cfg.clutter` rigid neighbours around the primary object, from a stream of their own (the
    object's placement and the camera draw as without them)."""
    rng = make_rng("episode-clutter", category, seed)
    cache = Path(cfg.cache_dir) if cfg.cache_dir is not None else default_cache_dir()
    instances = []
    for _ in range(int(rng.integers(cfg.clutter[0], cfg.clutter[1] + 1))):
        name = cfg.neighbour_categories[int(rng.integers(len(cfg.neighbour_categories)))]
        instances.append(build_instance(name, pick_instance(name, rng, cfg), cache))
    keep_out = []
    if world.object.instance.joint_limits.size:
        lo, hi = sweep_rectangle(world)
        if get_category(category).task == "open":  # the object faces the robot (-x): keep its front reachable
            lo = lo - np.array([cfg.front_access, 0.0])
        keep_out.append((lo, hi))
    return place_around(world, world.object, instances, rng, cfg.neighbours, keep_out)


def _place(world: World, spec: CategorySpec, inst: Instance, rng: np.random.Generator, cfg: SceneConfig
           ) -> int | None:
    """Pose and joint states by the task's rule; returns the joint an open task must open."""
    limits = inst.joint_limits.reshape(-1, 2)
    if spec.task == "pick":
        states = rng.uniform(limits[:, 0], limits[:, 1]) if spec.num_joints else np.zeros(0)
        if spec.name == "eyeglasses":
            states = rng.uniform(*cfg.eyeglasses_initial_range, size=spec.num_joints)
        world.set_joint_states(states)
        xy = np.array([rng.uniform(*cfg.pick_x_range), rng.uniform(*cfg.pick_y_range)])
        world.rest_on_table(xy, rng.uniform(-np.pi, np.pi))
        return None
    span = limits[:, 1] - limits[:, 0]
    states = limits[:, 0] + span * rng.uniform(*cfg.open_initial_fraction, size=spec.num_joints)
    if spec.name == "laptop":
        states[:] = rng.uniform(*cfg.laptop_initial_range, size=spec.num_joints)
    world.set_joint_states(states)
    yaw = np.pi + rng.uniform(-cfg.open_yaw_jitter, cfg.open_yaw_jitter)
    # Front face at the drawn x: the canonical +x half-extent, turned by the yaw, points at -x.
    half = inst.extents / 2
    reach_x = abs(np.cos(yaw)) * half[0] + abs(np.sin(yaw)) * half[1]
    front = dict(cfg.open_front_x_overrides).get(spec.name, cfg.open_front_x_range)
    xy = np.array([rng.uniform(*front) + reach_x, rng.uniform(*cfg.open_y_range)])
    T = world.rest_on_table(xy, yaw)
    return _target_joint(spec, inst, T, rng, cfg)


def _target_joint(spec: CategorySpec, inst: Instance, T_world_obj: np.ndarray, rng: np.random.Generator,
                  cfg: SceneConfig) -> int:
    """The joint to open, drawn by the seed among those whose handle the hand can reach.

    The Panda hand reaches 10 cm to either side of its closing axis, so a bar grasped with the
    fingers closing vertically must sit at least `min_handle_height` above the table.
    """
    joints = list(range(spec.num_joints))
    if spec.num_joints > 1 and "handle" in inst.features:
        points, parts = inst.feature("handle")
        z = transform_points(T_world_obj, points)[:, 2]
        child = {j.child: k for k, j in enumerate(spec.joints)}
        ok = [child[int(p)] for p, zk in zip(parts, z) if zk >= cfg.min_handle_height and int(p) in child]
        joints = sorted(ok) or joints
    return int(joints[int(rng.integers(len(joints)))])


def viewpoint(world: World, rng: np.random.Generator, cfg: SceneConfig) -> np.ndarray:
    """(4, 4) T_world_cam of the episode camera: looking at the primary object from `cfg`'s azimuth,
    elevation (each jittered) and size-scaled distance."""
    lo, hi = world.object_aabb()
    target = (lo + hi) / 2
    az = np.radians(cfg.camera_azimuth_deg + rng.uniform(-1, 1) * cfg.camera_jitter_deg)
    el = np.radians(cfg.camera_elevation_deg + rng.uniform(-1, 1) * cfg.camera_jitter_deg)
    dist = float(np.clip(cfg.camera_distance_per_size * np.linalg.norm(hi - lo), *cfg.camera_distance_range))
    eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, target)


__all__ = ["SceneConfig", "EpisodeScene", "ObjectEstimate", "build_scene", "default_cache_dir", "viewpoint",
           "sweep_rectangle"]
