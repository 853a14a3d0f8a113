"""Multi-object tabletop scenes: placement without overlap, then physics settling.

A scene is a list of instances placed on the table of a `World`:

1. Each object gets a footprint circle (radius: half its horizontal box diagonal upright, half
   its full diagonal when toppled). The first object (the scene's target) is placed uniformly in
   the placement region; each other object is drawn packed around it, its circle `gap` to
   `gap + max_neighbour_gap` from the target's, in a uniform direction (then, if no such spot is
   free, anywhere in the region). A draw that overlaps an earlier circle (plus `gap`) is redrawn,
   and an object with no free spot after `max_place_attempts` draws is left out.
2. Rigid objects are toppled with probability `toppled_fraction`: a uniformly random
   orientation, dropped from `drop_height` above the table. The others stand upright at a
   random yaw. Articulated objects always stand upright, with random joint states.
3. Physics runs until every object is at rest (speeds below `rest_speed` / `rest_spin`) or
   `max_settle_time` has passed. Objects that end below the table top (rolled off) are removed.
4. Each object's rest pose is classified from the angle between its canonical up axis and
   world up (`rest_pose_of`): "upright", "tilted" (leaning, e.g. on a neighbour), "side",
   "upside_down".

`place_around` crowds an object already placed by other rules (an episode's cabinet) with
neighbours by steps 1 to 4, the object standing for the target, and keeps them off given table
rectangles (the space its doors sweep).

Everything random comes from the RNG passed in. A single-object scene is the case of one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from sim.categories import Instance, get_category
from sim.geometry import make_transform, quat_to_matrix
from sim.world import ObjectBody, World

REST_POSES: tuple[str, ...] = ("upright", "tilted", "side", "upside_down")


@dataclass(frozen=True)
class ClutterConfig:
    """Placement region (world frame, metres), toppling and settling of a multi-object scene."""

    # A 40 cm square: tight enough that neighbours often hide part of the target.
    x_range: tuple[float, float] = (-0.20, 0.20)
    y_range: tuple[float, float] = (-0.20, 0.20)
    gap: float = 0.01
    # Neighbours stand close around the target, so that they hide parts of it from many views.
    max_neighbour_gap: float = 0.12
    # Whether a neighbour drawn close around the target must stand inside the region too (its
    # centre within x_range, y_range); by default it may stand up to a neighbour's distance past
    # the region's edge, as in the hard world's data.
    keep_inside: bool = False
    max_place_attempts: int = 60
    toppled_fraction: float = 0.3
    drop_height: tuple[float, float] = (0.01, 0.06)
    max_settle_time: float = 4.0
    settle_chunk: float = 0.1
    rest_speed: float = 0.005
    rest_spin: float = 0.05
    # Objects roll and spin forever on PyBullet's frictionless-rolling contacts; a little rolling
    # and spinning friction lets a toppled bottle come to rest within the settle time.
    rolling_friction: float = 0.002
    spinning_friction: float = 0.002

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "drop_height"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name} must be (low, high) with low <= high. Got {(lo, hi)}.")
        if not 0.0 <= self.toppled_fraction <= 1.0:
            raise ValueError(f"toppled_fraction must be in [0, 1]. Got {self.toppled_fraction}.")
        if self.max_place_attempts < 1 or self.max_settle_time < 0 or self.settle_chunk <= 0:
            raise ValueError("max_place_attempts must be >= 1, max_settle_time >= 0 and settle_chunk > 0.")


@dataclass
class SceneObject:
    """One object of a scene: its body, whether it was dropped toppled, and how it came to rest."""

    body: ObjectBody
    toppled: bool
    rest_pose: str = "upright"

    @property
    def instance(self) -> Instance:
        return self.body.instance


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) uniformly random rotation (a normalized Gaussian quaternion)."""
    return quat_to_matrix(rng.standard_normal(4))


def rest_pose_of(T_world_obj: np.ndarray) -> str:
    """How an object rests, from the angle between its canonical z and world z (degrees):
    < 20 upright, 20-70 tilted, 70-110 side, 110-160 tilted, > 160 upside_down."""
    angle = np.degrees(np.arccos(np.clip(np.asarray(T_world_obj)[2, 2], -1.0, 1.0)))
    if angle < 20.0:
        return "upright"
    if angle > 160.0:
        return "upside_down"
    if 70.0 <= angle <= 110.0:
        return "side"
    return "tilted"


def footprint_radius(instance: Instance, toppled: bool) -> float:
    """Radius of the circle an object may cover on the table (metres)."""
    ext = np.asarray(instance.extents, dtype=np.float64)
    return float(np.linalg.norm(ext if toppled else ext[:2]) / 2)


def _rect_distance(xy: np.ndarray, rect: tuple[np.ndarray, np.ndarray]) -> float:
    """Distance from a table point (2,) to a keep-out rectangle (lo (2,), hi (2,)); 0 inside."""
    lo, hi = rect
    return float(np.linalg.norm(xy - np.clip(xy, lo, hi)))


def _is_free(xy: np.ndarray, radius: float, placed: list[tuple[np.ndarray, float]],
             keep_out: Sequence[tuple[np.ndarray, np.ndarray]], gap: float) -> bool:
    """Whether a circle of `radius` at `xy` keeps `gap` from every placed circle and keep-out rectangle."""
    return (all(np.linalg.norm(xy - c) >= radius + r + gap for c, r in placed)
            and all(_rect_distance(xy, rect) >= radius + gap for rect in keep_out))


def _free_spot(radius: float, placed: list[tuple[np.ndarray, float]], rng: np.random.Generator,
               cfg: ClutterConfig) -> np.ndarray | None:
    """A table position for a circle of `radius` clear of `placed` (target first), or None."""
    for attempt in range(cfg.max_place_attempts):
        if placed and attempt < cfg.max_place_attempts // 2:
            (centre, r0), angle = placed[0], rng.uniform(-np.pi, np.pi)
            dist = r0 + radius + cfg.gap + rng.uniform(0.0, cfg.max_neighbour_gap)
            xy = centre + dist * np.array([np.cos(angle), np.sin(angle)])
            if cfg.keep_inside and not _inside(xy, cfg):
                continue
        else:
            xy = np.array([rng.uniform(*cfg.x_range), rng.uniform(*cfg.y_range)])
        if _is_free(xy, radius, placed, (), cfg.gap):
            return xy
    return None


def _inside(xy: np.ndarray, cfg: ClutterConfig) -> bool:
    return bool(cfg.x_range[0] <= xy[0] <= cfg.x_range[1] and cfg.y_range[0] <= xy[1] <= cfg.y_range[1])


def _drop(world: World, inst: Instance, xy: np.ndarray, toppled: bool, states: np.ndarray | None,
          rng: np.random.Generator, config: ClutterConfig) -> ObjectBody:
    """Load one object at table position `xy`: upright at a random yaw, or toppled (a random
    orientation `drop_height` above the table)."""
    body = world.add_object(inst)
    world.client.changeDynamics(body.body_id, -1, rollingFriction=config.rolling_friction,
                                spinningFriction=config.spinning_friction)
    if states is None:
        limits = inst.joint_limits.reshape(-1, 2)
        states = rng.uniform(limits[:, 0], limits[:, 1])
    world.set_joint_states(states, body)
    if toppled:
        T = make_transform(random_rotation(rng), np.array([xy[0], xy[1], 0.0]))
        world.set_object_pose(T, body)
        T[2, 3] += rng.uniform(*config.drop_height) - world.object_aabb(body)[0][2]
        world.set_object_pose(T, body)
    else:
        world.rest_on_table(xy, rng.uniform(-np.pi, np.pi), body)
    return body


def _settled(world: World, objects: list[SceneObject], config: ClutterConfig) -> list[SceneObject]:
    """Settle the objects; those that left the table are removed, the others get their rest pose."""
    settle(world, [o.body for o in objects], config)
    kept = []
    for obj in objects:
        if off_table(world, obj.body):
            world.remove_object(obj.body)
            continue
        obj.rest_pose = rest_pose_of(world.object_pose(obj.body))
        kept.append(obj)
    return kept


def place_objects(world: World, instances: list[Instance], rng: np.random.Generator,
                  config: ClutterConfig = ClutterConfig(),
                  joint_states: list[np.ndarray | None] | None = None) -> list[SceneObject]:
    """Load `instances` into `world` (beside what it holds), place and settle them.

    Args:
        world: the world; its table top is z = 0.
        instances: the scene's objects, target first (the target is always placed).
        rng: every draw of the scene.
        config: placement region, toppling, settling.
        joint_states: per instance, joint states to set (None: uniform within the limits).

    Returns:
        The objects that were placed and stayed on the table, in the order of `instances`
        (the target may be missing only if it rolled off the table).
    """
    placed: list[tuple[np.ndarray, float]] = []
    objects: list[SceneObject] = []
    for i, inst in enumerate(instances):
        spec = get_category(inst.category)
        toppled = not spec.articulated and rng.uniform() < config.toppled_fraction
        radius = footprint_radius(inst, toppled)
        xy = _free_spot(radius, placed, rng, config)
        if xy is None:
            if i == 0:  # the target: the region is empty so far, only a huge object misses it
                xy = np.array([np.mean(config.x_range), np.mean(config.y_range)])
            else:
                continue
        states = joint_states[i] if joint_states is not None else None
        body = _drop(world, inst, xy, toppled, states, rng, config)
        placed.append((xy, radius))
        objects.append(SceneObject(body, toppled))
    return _settled(world, objects, config)


def _spot_near(radius: float, near: tuple[np.ndarray, np.ndarray], placed: list[tuple[np.ndarray, float]],
               rng: np.random.Generator, cfg: ClutterConfig, keep_out: Sequence[tuple[np.ndarray, np.ndarray]]
               ) -> np.ndarray | None:
    """A table position for a circle of `radius` within `gap + max_neighbour_gap` of the rectangle
    `near` (half the draws; then anywhere in the region), clear of `placed` and `keep_out`."""
    lo, hi = near
    reach = radius + cfg.gap + cfg.max_neighbour_gap
    for attempt in range(cfg.max_place_attempts):
        if attempt < cfg.max_place_attempts // 2:
            xy = rng.uniform(lo - reach, hi + reach)
            if _rect_distance(xy, near) > reach:
                continue
        else:
            xy = np.array([rng.uniform(*cfg.x_range), rng.uniform(*cfg.y_range)])
        if _is_free(xy, radius, placed, keep_out, cfg.gap):
            return xy
    return None


def place_around(world: World, target: ObjectBody, instances: list[Instance], rng: np.random.Generator,
                 config: ClutterConfig = ClutterConfig(),
                 keep_out: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> list[SceneObject]:
    """Place neighbours around an object already on the table, then settle them.

    Half the draws for a neighbour fall within `gap + max_neighbour_gap` of the target's table
    rectangle (its box's footprint), the others anywhere in the region; a neighbour covers
    neither the target's rectangle nor a `keep_out` one, nor an earlier neighbour.

    Args:
        world: the world holding `target`.
        target: the object the neighbours crowd (it stays where it is; it is not settled here).
        instances: the neighbours (rigid: articulated ones would need joint states).
        rng: every draw.
        config: placement region (the neighbours' centres), toppling, settling.
        keep_out: table rectangles (lo (2,), hi (2,)) no neighbour may cover, e.g. the space the
            target's parts sweep as its joints move.

    Returns:
        The neighbours that found a spot and stayed on the table.
    """
    lo, hi = world.object_aabb(target)
    footprint = (np.asarray(lo[:2], dtype=np.float64), np.asarray(hi[:2], dtype=np.float64))
    rects = [footprint, *keep_out]
    placed: list[tuple[np.ndarray, float]] = []
    objects: list[SceneObject] = []
    for inst in instances:
        toppled = rng.uniform() < config.toppled_fraction
        radius = footprint_radius(inst, toppled)
        xy = _spot_near(radius, footprint, placed, rng, config, rects)
        if xy is None:
            continue
        objects.append(SceneObject(_drop(world, inst, xy, toppled, None, rng, config), toppled))
        placed.append((xy, radius))
    return _settled(world, objects, config)


def off_table(world: World, body: ObjectBody) -> bool:
    """Whether the object left the table: all of it below the table top, or its centre not over it."""
    half = np.asarray(world.config.table_size[:2]) / 2
    centre = world.object_pose(body)[:2, 3]
    return bool(world.object_aabb(body)[1][2] < 0.0 or not np.all(np.abs(centre) <= half))


def settle(world: World, bodies: list[ObjectBody], config: ClutterConfig = ClutterConfig()) -> float:
    """Step physics until every body rests or `max_settle_time` passes; returns the time stepped."""
    client = world.client
    steps = max(1, int(round(config.settle_chunk / world.config.time_step)))
    elapsed = 0.0
    while elapsed < config.max_settle_time:
        for _ in range(steps):
            client.stepSimulation()
        elapsed += steps * world.config.time_step
        moving = False
        for body in bodies:
            v, w = client.getBaseVelocity(body.body_id)
            if np.linalg.norm(v) > config.rest_speed or np.linalg.norm(w) > config.rest_spin:
                moving = True
                break
        if not moving:
            break
    return elapsed


__all__ = ["ClutterConfig", "SceneObject", "REST_POSES", "place_objects", "place_around", "settle", "rest_pose_of",
           "random_rotation", "footprint_radius", "off_table"]
