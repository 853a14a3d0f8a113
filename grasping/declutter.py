"""The declutter task (the clutter-removal protocol of VGN and GIGA): clear a table of rigid
objects one grasp at a time, and count grasp success (GSR) and declutter rate (DR).

A round (`run_round`):
1. `objects` rigid objects (bottle, bowl, can, mug, box; test-split shapes) are placed without
   overlap and settled by `sim.scene` (the hard world's placement; `toppled_fraction` of them
   dropped in a random orientation), in the arm's reach; the Panda stands at the table's edge.
2. Each turn the overview camera looks at the table, and every object's instance mask goes
   through the observation pipeline with the mask-error model on (`sim.observe`).
3. The target rule (`rank_targets`) ranks what perception saw, never ground truth: objects
   whose observed mask has at least `min_visible_pixels`, with the centroid of their observed
   points within `reach` of the robot base (horizontal distance), most visible pixels first.
4. The first ranked object for which a grasp is planned is attempted by the episode loop
   (`grasping.episode.run_attempt`: its category's estimator, the planner, mask errors on, the
   episode camera aimed at it). An object with no plan (no candidate passes, or the estimator
   fails before one) is skipped, and the next ranked one is tried.
5. A success is the pick's success rule (held 10 cm up for 2 s); the lifted object is then
   removed from the world (`World.remove_object`), so the next view is taken without it. After
   every attempt the hand opens, the arm is put back home, the scene settles, and objects that
   left the table are taken away (they count as placed, not removed).

A round ends when the table is clear (`clear`), after `max_consecutive_failures` failed
attempts in a row (`failures`), or when no seen object gives a plan (`no_grasp`).
GSR = successful attempts / attempts; DR = objects removed by the robot / objects placed (after
settling); each with a Wilson 95 % interval (`grasping.benchmark.wilson_interval`).
`declutter` runs rounds, one JSON line per round appended to a log as it finishes; rerunning
resumes from it (round r depends only on the seed and r, so more rounds extend a log).
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from grasping.benchmark import log_lines, read_log, wilson_interval
from grasping.episode import EpisodeConfig, run_attempt
from grasping.estimators import Estimator, make_estimator
from grasping.obstacles import obstacle_points
from grasping.planner import PlannerFactory
from grasping.robot import MAX_WIDTH, Panda, PandaConfig
from grasping.scene import EpisodeScene, SceneConfig, default_cache_dir, viewpoint
from grasping.types import EpisodeResult, Reason
from grasping.workers import map_in_workers
from sim.camera import Camera
from sim.categories import RIGID, build_instance, get_category, instance_ids
from sim.categories.registry import generate
from sim.geometry import look_at, transform_points
from sim.masks import MaskErrorConfig
from sim.observe import ObservationConfig, observe_object
from sim.sampling import HARD_MASK_ERRORS
from sim.scene import ClutterConfig, SceneObject, off_table, place_objects, rest_pose_of, settle
from sim.lifetime import release_freed_heap
from sim.seeding import derive_seed, make_rng
from sim.world import World, WorldConfig

# The protocol's three endings, and a round given up after its worker process died twice.
END_REASONS: tuple[str, ...] = ("clear", "failures", "no_grasp", "worker_died")

EstimatorFactory = Callable[[str], Estimator]
# `grasping.episode.run_attempt`'s signature: (scene, estimator, seed, config, planner, observer, mask_errors).
AttemptFn = Callable[..., EpisodeResult]


@dataclass(frozen=True)
class TargetRule:
    """Which seen objects may be targets, from the observed masks and points (world frame, metres)."""

    min_visible_pixels: int = 150
    # Horizontal distance from the robot base to the centroid of the object's observed points:
    # out to the Panda's reach (0.855 m); the planner's IK decides what is reachable within it.
    reach: tuple[float, float] = (0.25, 0.85)

    def __post_init__(self) -> None:
        if self.min_visible_pixels < 1 or not 0 <= self.reach[0] <= self.reach[1]:
            raise ValueError(f"min_visible_pixels must be >= 1 and reach (low, high) with 0 <= low <= high. "
                             f"Got {self.min_visible_pixels}, {self.reach}.")


@dataclass(frozen=True)
class DeclutterConfig:
    """A declutter round: its objects, their placement, the views, the target rule, the ending."""

    # Objects: `objects` drawn uniformly from `categories`, shapes from the split's first
    # `num_instances` (with `fit_gripper`, the first `num_instances` that fit: `fits_gripper`).
    objects: int = 5
    categories: tuple[str, ...] = RIGID
    split: str = "test"
    num_instances: int = 50
    fit_gripper: bool = True
    cache_dir: str | None = None  # None: grasping.scene.default_cache_dir()
    # The hard world's placement and settling, every object centred in a 25 x 40 cm patch in the
    # arm's reach (packed around the first, but not past the patch's edge).
    clutter: ClutterConfig = field(default_factory=lambda: ClutterConfig(x_range=(-0.05, 0.20), y_range=(-0.2, 0.2),
                                                                          keep_inside=True))
    # The hard world's instance-mask errors, on every view (overview and attempts).
    mask_errors: MaskErrorConfig = HARD_MASK_ERRORS
    # The overview cameras: look at the patch's centre from above the robot's left and right
    # shoulders, high enough to see all of it; each object is judged from the one showing it most.
    overview_distance: float = 0.9
    overview_elevation_deg: float = 60.0
    overview_azimuths_deg: tuple[float, ...] = (150.0, 210.0)
    target: TargetRule = field(default_factory=TargetRule)
    max_consecutive_failures: int = 2
    # Robot, episode camera and the attempt loop: the single-object episode's settings.
    scene: SceneConfig = field(default_factory=SceneConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)

    def __post_init__(self) -> None:
        if self.objects < 1:
            raise ValueError(f"--objects must be at least 1. Got {self.objects}.")
        if self.max_consecutive_failures < 1:
            raise ValueError(f"max_consecutive_failures must be >= 1. Got {self.max_consecutive_failures}.")
        if not self.overview_azimuths_deg:
            raise ValueError("overview_azimuths_deg needs at least one overview camera.")
        for c in self.categories:
            if get_category(c).articulated:
                raise ValueError(f"declutter takes rigid categories only ({', '.join(RIGID)}). Got {c!r}.")


@dataclass(frozen=True)
class SeenObject:
    """One object as the overview view shows it (from its observed mask, not ground truth).

    Attributes:
        index: the object's index in its round. visible_pixels: its observed mask's pixel count.
        centroid: (3,) world mean of its observed points (NaN when none has valid depth).
        obstacles: what the overview shows besides it, as obstacle points for its attempt.
    """

    index: int
    visible_pixels: int
    centroid: np.ndarray
    obstacles: np.ndarray | None = None  # (M, 3) world points of the rest of the overview (grasping.obstacles)


def rank_targets(seen: Sequence[SeenObject], T_world_base: np.ndarray, rule: TargetRule = TargetRule()) -> list[int]:
    """The target rule: indices of the seen objects that may be grasped, best first.

    An object qualifies when its observed mask has at least `rule.min_visible_pixels` and the
    horizontal distance from the robot base (`T_world_base` (4, 4)) to its observed centroid
    lies within `rule.reach`; qualifying objects go most visible first (the estimate is best
    where the view is fullest, and it is the object least covered by others), ties nearest the
    base first.
    """
    base = np.asarray(T_world_base, dtype=np.float64)[:2, 3]
    ok = []
    for s in seen:
        if s.visible_pixels < rule.min_visible_pixels or not np.all(np.isfinite(s.centroid)):
            continue
        dist = float(np.linalg.norm(s.centroid[:2] - base))
        if rule.reach[0] <= dist <= rule.reach[1]:
            ok.append((-s.visible_pixels, dist, s.index))
    return [i for _, _, i in sorted(ok)]


def why_not_target(s: SeenObject, T_world_base: np.ndarray, rule: TargetRule = TargetRule()) -> str | None:
    """Why the target rule passes over a seen object: "few_pixels", "no_depth", "out_of_reach",
    or None when it qualifies (`rank_targets`)."""
    if s.visible_pixels < rule.min_visible_pixels:
        return "few_pixels"
    if not np.all(np.isfinite(s.centroid)):
        return "no_depth"
    dist = float(np.linalg.norm(s.centroid[:2] - np.asarray(T_world_base, dtype=np.float64)[:2, 3]))
    return None if rule.reach[0] <= dist <= rule.reach[1] else "out_of_reach"


# The gripper's opening less a centimetre of clearance: a box fits the hand in every resting pose
# when its middle side is at most this (lying flat, its two longer sides are horizontal).
FIT_SIDE_M = MAX_WIDTH - 0.01


def fits_gripper(category: str, instance_id: int) -> bool:
    """Whether the parallel-jaw hand can close across the object however it comes to rest.

    Only boxes can fail: a box lying on its largest face shows its middle and longest sides, and
    no pick rule closes across more than the opening. Bottles, cans (diameters 4-7 cm), mugs
    (across the body less the handle) and bowls (at the rim) always leave a graspable side.
    """
    if category != "box":
        return True
    size = np.sort(np.diff(generate(category, int(instance_id)).bounds(), axis=0).ravel())
    return bool(size[1] <= FIT_SIDE_M)


def instance_pool(category: str, config: DeclutterConfig) -> np.ndarray:
    """(num_instances,) the ids a round draws `category`'s shapes from: the split's first
    `num_instances`, or with `config.fit_gripper` its first `num_instances` that fit the hand."""
    if not config.fit_gripper:
        return instance_ids(config.split, config.num_instances)
    return _fitting_ids(category, config.split, config.num_instances)


@functools.lru_cache(maxsize=None)
def _fitting_ids(category: str, split: str, count: int) -> np.ndarray:
    """The split's first `count` ids of `category` that fit the gripper (built once per process:
    a box takes tens of milliseconds to generate)."""
    ids = instance_ids(split, 20 * count)
    pool = [i for i in ids if fits_gripper(category, int(i))][:count]
    if len(pool) < count:
        raise ValueError(f"only {len(pool)} {category} shapes of the first {len(ids)} fit the gripper; "
                         f"lower num_instances below {count}.")
    return np.asarray(pool, dtype=np.int64)


def round_seed(seed: int, index: int) -> int:
    """Round `index` of a declutter run with seed `seed` (its objects, placement, views, attempts)."""
    return derive_seed("declutter", int(seed), int(index)) % 2**31


class _PlanWatcher:
    """Episode hooks: whether the attempt executed a plan (else it found no grasp to try)."""

    def __init__(self) -> None:
        self.planned = False

    def on_plan(self, plan: Any) -> None:
        self.planned = True


def overview_poses(config: DeclutterConfig) -> list[np.ndarray]:
    """(4, 4) T_world_cam of each overview camera (`config.overview_azimuths_deg`)."""
    cx, cy = np.mean(config.clutter.x_range), np.mean(config.clutter.y_range)
    target = np.array([cx, cy, 0.04])
    el = np.radians(config.overview_elevation_deg)
    poses = []
    for az in np.radians(config.overview_azimuths_deg):
        eye = target + config.overview_distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                                            np.sin(el)])
        poses.append(look_at(eye, target))
    return poses


def look(world: World, camera: Camera, T_world_cams: Sequence[np.ndarray], objects: dict[int, SceneObject],
         rng: np.random.Generator, config: DeclutterConfig, robot_id: int | None = None) -> list[SeenObject]:
    """Render the overviews and pass each object's mask through the observation pipeline.

    Each object is seen as the overview that shows it most pixels shows it (its mask and
    centroid); its obstacle points are what every overview shows besides it (the robot,
    `robot_id`, filtered out as in `grasping.obstacles`).
    """
    obs_cfg = ObservationConfig(mask_errors=config.mask_errors)
    best: dict[int, tuple[int, np.ndarray]] = {}
    obstacles: dict[int, list[np.ndarray]] = {k: [] for k in objects}
    for T_world_cam in T_world_cams:
        render = camera.render(world.client, T_world_cam)
        robot = render.seg_body == robot_id if robot_id is not None else None
        for k, obj in objects.items():
            view = observe_object(render, obj.body.body_id, obj.body.part_links, camera.intrinsics.K, rng, obs_cfg)
            pts = transform_points(T_world_cam, view.points)
            pixels = int(view.mask.sum())
            if k not in best or pixels > best[k][0]:
                best[k] = (pixels, pts.mean(axis=0) if len(pts) else np.full(3, np.nan))
            obstacles[k].append(obstacle_points(view.depth, camera.intrinsics.K, T_world_cam, view.mask, robot))
    return [SeenObject(k, best[k][0], best[k][1], np.concatenate(obstacles[k])) for k in objects]


def _draw_instances(rng: np.random.Generator, config: DeclutterConfig):
    pools = {c: instance_pool(c, config) for c in config.categories}
    cache = Path(config.cache_dir) if config.cache_dir is not None else default_cache_dir()
    out = []
    for _ in range(config.objects):
        category = config.categories[int(rng.integers(len(config.categories)))]
        ids = pools[category]
        out.append(build_instance(category, int(ids[int(rng.integers(len(ids)))]), cache))
    return out


def _tidy(world: World, robot: Panda, remaining: dict[int, SceneObject], config: DeclutterConfig) -> list[int]:
    """After an attempt: the hand open and the arm home, the scene at rest; returns the objects
    that left the table (taken away)."""
    robot.reset()
    settle(world, [o.body for o in remaining.values()], config.clutter)
    fell = [k for k, o in remaining.items() if off_table(world, o.body)]
    for k in fell:
        world.remove_object(remaining.pop(k).body)
    return fell


def run_round(index: int, seed: int, estimator_for: EstimatorFactory, planner: PlannerFactory | None = None,
              config: DeclutterConfig = DeclutterConfig(), attempt_fn: AttemptFn = run_attempt) -> dict[str, Any]:
    """One declutter round (module docstring) as a JSON-ready log line.

    Args:
        index: the round's index; with `seed` it fixes everything random in the round.
        seed: the run's seed.
        estimator_for: `category -> Estimator` (cache it: it is called once per attempt).
        planner: the planner factory every attempt uses (default `GraspPlanner`).
        config: the round's settings.
        attempt_fn: runs one attempt on a target's scene (default `run_attempt`); it must call
            the observer's `on_plan` when it executes a plan.

    Returns:
        {"round", "seed", "placed": [{"index", "category", "instance_id", "rest_pose"}],
        "attempts": [{"index", "category", "rest_pose", "visible_pixels", "success", "reason",
        "detail", "seed", "seconds"}], "skipped": [{"index", "category", "reason", "detail"}],
        "removed": [index], "fell": [index], "end": one of END_REASONS, "seconds"}, and with the
        ending "no_grasp" "left": [{"index", "category", "visible_pixels", "reach_m", "why"}] (why each object
        left was not attempted: "no_plan", or the target rule's `why_not_target`). Rest poses
        are the simulator's (an attempt's: as the object lay when it was tried), for the report
        only; no decision reads them.
    """
    t0 = time.perf_counter()
    rseed = round_seed(seed, index)
    rng = make_rng("declutter-scene", rseed)
    view_rng = make_rng("declutter-views", rseed)
    instances = _draw_instances(rng, config)
    scfg = config.scene
    world = World(WorldConfig())
    line: dict[str, Any] = {"round": int(index), "seed": rseed, "placed": [], "attempts": [], "skipped": [],
                            "removed": [], "fell": [], "end": None}
    try:
        world.client.setPhysicsEngineParameter(numSolverIterations=scfg.solver_iterations)
        placed = place_objects(world, instances, rng, config.clutter)
        robot = Panda(world.client, PandaConfig(base_position=scfg.robot_base, couple_fingers=True))
        settle(world, [o.body for o in placed], config.clutter)
        camera = Camera(scfg.camera)
        T_overviews = overview_poses(config)
        remaining = dict(enumerate(placed))
        line["placed"] = [{"index": k, "category": o.instance.category, "instance_id": int(o.instance.instance_id),
                           "rest_pose": o.rest_pose} for k, o in remaining.items()]
        failures = 0
        calls = 0
        while line["end"] is None:
            if not remaining:
                line["end"] = "clear"
                break
            seen = {s.index: s for s in look(world, camera, T_overviews, remaining, view_rng, config, robot.uid)}
            attempted = False
            for k in rank_targets(list(seen.values()), robot.T_world_base, config.target):
                obj = remaining[k]
                world.object = obj.body  # the episode loop acts on the world's primary object
                spec = get_category(obj.instance.category)
                scene = EpisodeScene(world, robot, camera, spec, obj.instance, viewpoint(world, view_rng, scfg),
                                     None, view_rng, scfg, prior_obstacles=seen[k].obstacles)
                watcher = _PlanWatcher()
                aseed = derive_seed("declutter-attempt", rseed, calls) % 2**31
                calls += 1
                t = time.perf_counter()
                try:
                    result = attempt_fn(scene, estimator_for(spec.name), aseed, config.episode, planner, watcher,
                                        config.mask_errors)
                except (ValueError, FileNotFoundError):
                    raise  # no estimator or rule for the category: the run's error, not the attempt's
                except Exception as exc:  # the round outlives one attempt's bug, and says so
                    result = EpisodeResult(False, Reason.BAD_INPUT, aseed, detail=f"crashed: {type(exc).__name__}: {exc}")
                if not watcher.planned:
                    line["skipped"].append({"index": k, "category": spec.name, "reason": result.reason.value,
                                            "detail": result.detail})
                    continue
                attempted = True
                line["attempts"].append({
                    "index": k, "category": spec.name, "rest_pose": rest_pose_of(world.object_pose(obj.body)),
                    "visible_pixels": seen[k].visible_pixels, "success": bool(result.success),
                    "reason": result.reason.value, "detail": result.detail, "seed": aseed,
                    "seconds": round(time.perf_counter() - t, 3)})
                if result.success:
                    world.remove_object(remaining.pop(k).body)
                    line["removed"].append(k)
                    failures = 0
                else:
                    failures += 1
                line["fell"] += _tidy(world, robot, remaining, config)
                break
            if not attempted:
                line["end"] = "no_grasp"
                skipped = {s["index"] for s in line["skipped"]}
                base = robot.T_world_base[:2, 3]
                line["left"] = [{"index": k, "category": o.instance.category, "visible_pixels": seen[k].visible_pixels,
                                 "reach_m": round(float(np.linalg.norm(seen[k].centroid[:2] - base)), 3),
                                 "why": "no_plan" if k in skipped else why_not_target(seen[k], robot.T_world_base,
                                                                                      config.target)}
                                for k, o in remaining.items()]
            elif failures >= config.max_consecutive_failures:
                line["end"] = "failures"
    finally:
        world.close()
    line["seconds"] = round(time.perf_counter() - t0, 3)
    return line


# Summary and the run ---------------------------------------------------------------------------


def _rate(successes: int, n: int) -> dict[str, Any]:
    """Percent (None when n is 0: nothing to rate) and the Wilson 95 % interval."""
    lo, hi = wilson_interval(successes, n)
    return {"rate": 100.0 * successes / n if n else None, "ci95": [lo, hi]}


def summarize_rounds(lines: Sequence[dict[str, Any]], estimator: str) -> dict[str, Any]:
    """The declutter JSON: `gsr` and `dr` (percent) with Wilson 95 % intervals (`gsr_ci95`,
    `dr_ci95`), `rounds`, `attempts`, `successes`, `placed`, `removed`, failure reasons, round
    endings, and the same per category and per rest pose of the attempted objects."""
    attempts = [a for line in lines for a in line["attempts"]]
    placed = [p for line in lines for p in line["placed"]]
    removed = {(line["round"], k) for line in lines for k in line["removed"]}

    def failures(rows: list[dict[str, Any]]) -> dict[str, int]:
        out: dict[str, int] = {}
        for a in rows:
            if not a["success"]:
                out[a["reason"]] = out.get(a["reason"], 0) + 1
        return dict(sorted(out.items()))

    def block(rows: list[dict[str, Any]], objs: list[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
        s = sum(1 for a in rows if a["success"])
        r = sum(1 for key in objs if key in removed)
        gsr, dr = _rate(s, len(rows)), _rate(r, len(objs))
        return {"attempts": len(rows), "successes": s, "gsr": gsr["rate"], "gsr_ci95": gsr["ci95"],
                "placed": len(objs), "removed": r, "dr": dr["rate"], "dr_ci95": dr["ci95"],
                "failures": failures(rows)}

    keyed = [((line["round"], p["index"]), p) for line in lines for p in line["placed"]]
    per_category = {}
    for c in sorted({p["category"] for p in placed}):
        per_category[c] = block([a for a in attempts if a["category"] == c],
                                [key for key, p in keyed if p["category"] == c])
    per_rest_pose = {}
    for pose in sorted({p["rest_pose"] for p in placed}):
        per_rest_pose[pose] = block([a for a in attempts if a["rest_pose"] == pose],
                                    [key for key, p in keyed if p["rest_pose"] == pose])
    total = block(attempts, [key for key, _ in keyed])
    ends = {e: sum(1 for line in lines if line["end"] == e) for e in END_REASONS}
    return {"task": "declutter", "estimator": estimator, "rounds": len(lines), **total, "ends": ends,
            "skipped": sum(len(line["skipped"]) for line in lines),
            "per_category": per_category, "per_rest_pose": per_rest_pose}


def run_identity(seed: int, estimator: str, config: DeclutterConfig, checkpoint_dir: str | None) -> dict[str, Any]:
    """What a log line must match to be reused: everything that decides a round but its index
    (so a run with more rounds extends a log of fewer)."""
    text = json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)
    return {"task": "declutter", "seed": int(seed), "estimator": estimator, "objects": config.objects,
            "checkpoints": checkpoint_dir, "config": hashlib.sha256(text.encode()).hexdigest()[:16]}


_rounds: dict[str, Any] = {}  # a process's round-running state (`_init_rounds`)


def _init_rounds(seed: int, estimator: str, factory: EstimatorFactory | None, checkpoint_dir: str | None,
                 config: DeclutterConfig, planner: PlannerFactory | None, attempt_fn: AttemptFn,
                 identity: dict[str, Any], threads: int | None) -> None:
    """Ready this process to run rounds: one estimator per category, built on first use."""
    if threads is not None:
        import torch

        torch.set_num_threads(threads)  # one worker per core: intra-op threads would fight over them
    cache: dict[str, Estimator] = {}

    def estimator_for(category: str) -> Estimator:
        if category not in cache:
            cache[category] = factory(category) if factory is not None else make_estimator(
                estimator, category, checkpoint_dir, **config.episode.estimator_options())
        return cache[category]

    _rounds.update(seed=seed, estimator=estimator, estimator_for=estimator_for, config=config, planner=planner,
                   attempt_fn=attempt_fn, identity=identity)


def _run_round(index: int) -> dict[str, Any]:
    """Round `index` as its log line (in whichever process `_init_rounds` readied)."""
    r = _rounds
    line = run_round(index, r["seed"], r["estimator_for"], r["planner"], r["config"], r["attempt_fn"])
    release_freed_heap()
    return {"estimator": r["estimator"], "run": r["identity"], **line}


def declutter(rounds: int, seed: int, estimator: str = "oracle", factory: EstimatorFactory | None = None,
              config: DeclutterConfig = DeclutterConfig(), log_path: str | os.PathLike | None = None,
              checkpoint_dir: str | None = None, planner: PlannerFactory | None = None,
              progress: Callable[[dict[str, Any]], None] | None = None,
              attempt_fn: AttemptFn = run_attempt, workers: int = 1, ray: str | None = None) -> dict[str, Any]:
    """Run (or resume) `rounds` declutter rounds and return the summary (`summarize_rounds`).

    Args:
        rounds: rounds to run (0..rounds-1).
        seed: the run's seed (`round_seed`).
        estimator: the estimator's name ("oracle", "flow6d", "regression"; recorded in the summary).
        factory: `category -> Estimator` instead of `make_estimator(estimator, ...)`.
        config: the rounds' settings.
        log_path: JSON lines, one round a line, appended as rounds finish; resumed from.
        checkpoint_dir: where named estimators find their checkpoints.
        planner: the planner factory (default `GraspPlanner`).
        progress: called with each round's line (read-back ones first).
        attempt_fn: runs one attempt (see `run_round`).
        workers: processes running rounds at once (`grasping.workers`: a round whose worker dies
            is retried once, then logged with the ending `worker_died`); with more than one,
            `factory`, `planner` and `attempt_fn` must pickle. Results do not depend on it.
        ray: run the rounds as Ray tasks ("local" or a cluster's address; `sim.distributed`)
            instead, with the same death rule; the log and summary are the same.

    Raises:
        ValueError: bad counts, a missing checkpoint, or a log of another configuration.
    """
    if rounds < 1:
        raise ValueError(f"--rounds must be at least 1. Got {rounds}.")
    if workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {workers}.")
    identity = run_identity(seed, estimator, config, checkpoint_dir)
    initargs = (seed, estimator, factory, checkpoint_dir, config, planner, attempt_fn, identity,
                1 if workers > 1 or ray is not None else None)
    _init_rounds(*initargs)  # this process's estimators: the rounds' when they run here
    for category in config.categories:  # a missing checkpoint fails now, not rounds later
        _rounds["estimator_for"](category)
    path = None if log_path is None else Path(log_path)
    done = {} if path is None else read_log(path, identity, key=lambda line: int(line["round"]))
    lines = [done[r] for r in range(rounds) if r in done]
    if progress is not None:
        for line in lines:
            progress(line)
    todo = [r for r in range(rounds) if r not in done]

    def died(index: int, note: str) -> dict[str, Any]:
        return {"estimator": estimator, "run": identity, "round": index, "seed": round_seed(seed, index),
                "placed": [], "attempts": [], "skipped": [], "removed": [], "fell": [], "end": "worker_died",
                "detail": note.replace("job", "round"), "seconds": 0.0}

    if ray is not None:
        from sim.distributed import map_in_ray

        new = map_in_ray(todo, _init_rounds, initargs, _run_round, died, ray)
    elif workers > 1 and len(todo) > 1:
        new = map_in_workers(todo, workers, _init_rounds, initargs, _run_round, died)
    else:
        new = (_run_round(r) for r in todo)
    lines += log_lines(new, path, progress)
    lines.sort(key=lambda line: line["round"])
    summary = summarize_rounds(lines, estimator)
    summary["config"] = {"rounds": rounds, "seed": seed, "objects": config.objects, "fit_gripper": config.fit_gripper,
                         "toppled_fraction": config.clutter.toppled_fraction,
                         "mask_errors": config.mask_errors.enabled, "hypotheses": config.episode.hypotheses,
                         "sampler_steps": config.episode.sampler_steps, "tracking": config.episode.tracking}
    return summary


__all__ = ["DeclutterConfig", "TargetRule", "SeenObject", "rank_targets", "why_not_target", "fits_gripper",
           "instance_pool", "round_seed", "overview_poses", "look",
           "run_round", "summarize_rounds", "run_identity", "declutter", "RIGID", "END_REASONS"]
