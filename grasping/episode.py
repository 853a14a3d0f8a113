"""One closed-loop episode: observe, estimate, plan, act phase by phase, re-observe, check success.

The loop re-renders and re-estimates after the pre-grasp and the approach (re-planning from where
the arm is when the target has moved), after the lift, and between the segments of an opening
motion (each segment follows the latest estimate of the joint). An opening the arm cannot finish
in one grasp is continued by a regrasp: let go, plan again from where the part now is, with the
goal still counted from the joint's first estimated state. Success is read from the
simulator, never from the estimate, by the rule in `grasping.success` (the one the planner aims at):
- pick: the object's lowest point stays at least `pick_height` (10 cm) above the table for the
  whole `hold_time` (2 s) after the lift, and both fingers still touch it at the end;
- open: the target joint's state, after the gripper has let go, exceeds its initial state by
  max(half the initial remaining range, 30 deg | 10 cm) (capped at 98 % of the remaining range),
  and the object stands within `max_tilt_deg` of upright.
The plan's phases run in order, each by its kind (`PhaseKind`), with the checks its role asks
for (`PhaseRole`). The planner is an argument (a factory, `GraspPlanner` by default).
Bad input ends the episode with `Reason.BAD_INPUT` and a one-line detail, never an exception.
"""
from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from grasping.actuation import hand_motion
from grasping.control import Controller, ControllerConfig, MotionResult
from grasping.estimators import Estimator, EstimatorError, HiddenObjectError, ObjectEstimate, make_estimator, to_world
from grasping.feasibility import TABLE_TOUCH, ArmModel, Clutter, clutter_hits, links_clear
from grasping.free_motion import densify
from grasping.gripper import raised, retreat, withdrawn
from grasping.ik import PandaIK
from grasping.observation import Observation, observe
from grasping.plan_types import GraspPlan, PlanFailure, PlannerConfig
from grasping.planner import GraspPlanner, PlannerFactory
from grasping.robot import MAX_WIDTH
from grasping.scene import EpisodeScene, SceneConfig, build_scene
from grasping.success import SuccessConfig, held, opened, required_opening
from grasping.types import EpisodeResult, Phase, PhaseKind, PhaseRole, Reason
from sim.bullet import pybullet
from sim.categories import get_category
from sim.geometry import axis_angle_to_matrix, rotation_angle_deg
from sim.masks import MaskErrorConfig
from sim.noise import DepthNoiseConfig
from sim.seeding import make_rng

# Torch's intra-op threads while an episode runs, in benchmark workers and `flow6d episode` alike.
# Estimates round differently with the thread count, and a grasp on the edge of a limit (a close
# phase's timeout) can flip with them, so a trial replays exactly only with the same count.
EPISODE_THREADS = 1
SEARCHED_PATH_STEP = 0.02  # rad: the steps a searched free motion is run in


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything besides (category, seed, estimator) that decides an episode."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)  # what the episode checks, the planner aims at
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    time_budget: float = 60.0  # simulated seconds for the whole episode
    # Checkpoint estimators: resampled runs pooled per estimate (None: the checkpoint's, 3).
    hypotheses: int | None = None
    # Flow6D checkpoints: (DFM, CFM) sampler steps (None: the checkpoint's, the paper's 10 and 10).
    sampler_steps: tuple[int, int] | None = None
    # Flow6D checkpoints: re-estimate each view from the one before (`perception.tracking`)
    # instead of from scratch, cold-starting where the cloud disagrees with the prior. The other
    # estimators have no prior to track from and estimate every view from scratch.
    tracking: bool = True
    max_plans: int = 4  # plans tried (re-plans after a moved target or a failed grasp included)
    # Re-plan when a new estimate moves the planned grasp by more than this.
    # Re-plan at the pre-grasp only past these: with the hand in view the re-estimate moves by
    # 1.5 to 2 cm on its own (occlusion), and re-planning that close to the object failed the
    # clearance checks (laptop with flow6d: 11/50 at 1 cm, 4/4 at 3 cm on seeds 0-3); a
    # `--disturb` push (pick 3 to 6 cm) still exceeds them.
    replan_translation: float = 0.025
    # Open tasks: a cabinet's estimate jitters by 2 to 3 cm from view to view with nothing moved
    # (dishwasher: 3 re-plans in a row, each from a still scene); a grasp that misses the handle
    # closes on nothing and plans again anyway.
    replan_translation_open: float = 0.05
    # ... but a push (a lid lifted or a door pressed by the closed fingers) that misses its part
    # holds nothing to check: it re-plans past the picks' distance. At 5 cm a pushed laptop (2 to
    # 4 cm, `--disturb`) was never re-planned, and the lift went in where the lid had been.
    replan_translation_push: float = 0.025
    replan_rotation_deg: float = 15.0
    # ... and only while at least this fraction of the first view's object points is visible.
    occluded_fraction: float = 0.5
    # Views per planning decision (the first plan, each re-plan, the pre-grasp check), and the
    # rotation weight (m per rad) of the medoid that picks one estimate among them.
    consensus_views: int = 3
    consensus_rad_m: float = 0.05
    max_actuation_segments: int = 40
    # The joint axis the hand turns about while opening: "plan" (the estimate the plan was made
    # from, with the hand out of view) or "latest" (re-estimated before every segment).
    actuation_axis: str = "plan"
    # Open tasks: times the hand may let go and grasp again to continue an opening (each uses a plan).
    max_regrasps: int = 2
    # After an abandoned grasp the hand backs out along its approach axis this far (m); before a
    # lift (a regrasp) only until it has descended `back_off_descent`, but at least `back_off_min`.
    back_off_distance: float = 0.08
    back_off_min: float = 0.03
    back_off_descent: float = 0.01
    # Disturbance: the object is displaced this far (m) and turned (rad) at the pre-grasp pose.
    disturb_shift: tuple[float, float] = (0.03, 0.06)
    disturb_yaw: float = 0.5
    disturb_shift_open: tuple[float, float] = (0.02, 0.04)
    disturb_yaw_open: float = 0.08

    def __post_init__(self) -> None:
        if self.hypotheses is not None and self.hypotheses < 1:
            raise ValueError(f"hypotheses must be >= 1. Got {self.hypotheses}.")
        if self.sampler_steps is not None and (len(self.sampler_steps) != 2 or min(self.sampler_steps) < 1):
            raise ValueError(f"sampler_steps must be (DFM, CFM) steps, each >= 1. Got {self.sampler_steps}.")
        if self.actuation_axis not in ("plan", "latest"):
            raise ValueError(f"actuation_axis must be 'plan' or 'latest'. Got {self.actuation_axis!r}.")
        if not 0.0 < self.back_off_min <= self.back_off_distance or self.back_off_descent < 0.0:
            raise ValueError(f"need 0 < back_off_min <= back_off_distance and back_off_descent >= 0. "
                             f"Got {self.back_off_min}, {self.back_off_distance}, {self.back_off_descent}.")
        if self.consensus_views < 1:
            raise ValueError(f"consensus_views must be >= 1. Got {self.consensus_views}.")
        if self.time_budget <= 0 or self.max_plans < 1:
            raise ValueError(f"time_budget must be > 0 and max_plans >= 1. Got {self.time_budget}, {self.max_plans}.")

    def estimator_options(self) -> dict[str, Any]:
        """What `make_estimator` takes from this config, for every caller that builds one."""
        return {"hypotheses": self.hypotheses, "sampler_steps": self.sampler_steps, "tracking": self.tracking}


def back_off_distance(T_world_tcp: np.ndarray, lift_after: bool, config: EpisodeConfig) -> float:
    """How far (m) the open hand at `T_world_tcp` (4, 4) backs out along its approach axis after
    an abandoned grasp.

    A handle grasped on a door opened downwards has its approach axis tilted with the door, so
    backing out lowers the hand; from a low handle the full `back_off_distance` drove the forearm
    into the table. When a lift follows (`lift_after`: a regrasp), the hand backs out only until
    it has descended `back_off_descent`, but at least `back_off_min` (the pads clear the bar).
    """
    sink = float(T_world_tcp[2, 2])  # metres the hand descends per metre backed out
    if not lift_after or sink <= 0.0:
        return config.back_off_distance
    return float(np.clip(config.back_off_descent / sink, config.back_off_min, config.back_off_distance))


class EpisodeObserver:
    """Hooks called at clear points of an episode; every one is optional (no-op here).

    A recorder (e.g. the rerun one) subclasses this or provides any subset of the methods.
    """

    def on_start(self, scene: EpisodeScene) -> None: ...
    def on_observation(self, observation: Observation) -> None: ...
    def on_estimate(self, estimate: Any, world_estimate: ObjectEstimate) -> None: ...
    def on_plan(self, plan: GraspPlan) -> None: ...
    # Planning failed (the episode ends): why, and the labels of candidates excluded after failing earlier.
    def on_plan_failure(self, failure: PlanFailure, excluded: tuple[str, ...]) -> None: ...
    def on_step(self, controller: Controller) -> None: ...
    def on_phase(self, name: str, result: MotionResult) -> None: ...
    def on_outcome(self, result: EpisodeResult) -> None: ...


class ObserverGroup:
    """Several observers as one: each hook goes to every member that has it, in their order."""

    def __init__(self, *observers: Any):
        self.observers = [o for o in observers if o is not None]

    @property
    def wants_trace(self) -> bool:
        """Whether any member asks for the estimator's sampler trace (the rerun recorder does)."""
        return any(getattr(o, "wants_trace", False) for o in self.observers)

    def __getattr__(self, hook: str):
        fns = [getattr(o, hook) for o in self.__dict__.get("observers", ()) if hasattr(o, hook)]
        if not hook.startswith("on_") or not fns:
            raise AttributeError(hook)

        def call(*args: Any) -> None:
            for fn in fns:
                fn(*args)

        return call


def medoid_index(T: np.ndarray, rad_m: float) -> int:
    """Index of the pose nearest all the others: (V, 4, 4) poses, distance = metres + `rad_m` x radians."""
    d = np.linalg.norm(T[:, None, :3, 3] - T[None, :, :3, 3], axis=-1)
    rel = np.einsum("iab,jac->ijbc", T[:, :3, :3], T[:, :3, :3])  # R_i^T R_j
    angle = np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))
    return int(np.argmin((d + rad_m * angle).sum(1)))


_IK: PandaIK | None = None


def shared_ik() -> PandaIK:
    """One IK model per process (building the chain takes a moment)."""
    global _IK
    if _IK is None:
        _IK = PandaIK()
    return _IK


class _Stop(Exception):
    """Ends the episode with a result."""

    def __init__(self, reason: Reason, detail: str):
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


class _Replan(Exception):
    """Abandon the current plan and plan again from here."""

    def __init__(self, detail: str, exclude: str | None = None, reason: Reason = Reason.NO_GRASP,
                 regrasp: bool = False):
        super().__init__(detail)
        self.detail = detail
        self.exclude = exclude
        self.reason = reason
        self.regrasp = regrasp


def _call(observer: Any, hook: str, *args) -> None:
    fn = getattr(observer, hook, None) if observer is not None else None
    if fn is not None:
        fn(*args)


def run_episode(category: str, seed: int, estimator: str | Estimator = "oracle", disturb: bool = False,
                observer: Any = None, config: EpisodeConfig | None = None,
                checkpoint_dir: str | None = None, planner: PlannerFactory | None = None) -> EpisodeResult:
    """Run one headless episode and return its outcome (never raises for bad input).

    Args:
        category: object category; its task (pick or open) comes from `sim.categories`.
        seed: fixes the instance, placement, camera, noise and IK restarts.
        estimator: an `Estimator`, or the name of one ("oracle", "flow6d", "regression").
        disturb: displace the object while the arm waits at the pre-grasp pose.
        observer: optional hooks (see `EpisodeObserver`).
        config: episode parameters.
        checkpoint_dir: where named estimators find `<category>.pt` (default assets/checkpoints).
        planner: `(category, kinematics, planner config, success config) -> planner`, called once
            the arm exists; default `GraspPlanner`. The planner is called as
            `planner(observation, estimate, joint=, exclude=, start_state=)` (see `grasping.planner.Planner`).
    """
    cfg = config if config is not None else EpisodeConfig()
    t0 = time.perf_counter()

    def bad(detail: str) -> EpisodeResult:
        result = EpisodeResult(False, Reason.BAD_INPUT, int(seed), {"total": time.perf_counter() - t0}, detail)
        _call(observer, "on_outcome", result)
        return result

    try:
        get_category(category)
        # A recording observer asks for the estimator's internals (`wants_trace`).
        trace = bool(getattr(observer, "wants_trace", False))
        est = (make_estimator(estimator, category, checkpoint_dir, trace=trace, **cfg.estimator_options())
               if isinstance(estimator, str) else estimator)
    except (ValueError, FileNotFoundError) as exc:
        return bad(str(exc).splitlines()[0])
    try:
        scene = build_scene(category, int(seed), cfg.scene)
    except (ValueError, RuntimeError, OSError, pybullet.error) as exc:
        return bad(f"cannot build the {category} scene: {str(exc).splitlines()[0]}")
    with scene:
        try:
            episode = _Episode(scene, est, int(seed), disturb, observer, cfg, planner or GraspPlanner)
        except ValueError as exc:  # e.g. a category without a grasp rule
            return bad(str(exc).splitlines()[0])
        result = episode.run()
    result.timings["total"] = time.perf_counter() - t0
    _call(observer, "on_outcome", result)
    return result


def run_attempt(scene: EpisodeScene, estimator: Estimator, seed: int, config: EpisodeConfig | None = None,
                planner: PlannerFactory | None = None, observer: Any = None,
                mask_errors: MaskErrorConfig | None = None) -> EpisodeResult:
    """The episode loop on a scene built elsewhere (e.g. one object of a cluttered table,
    `grasping.declutter`): `scene.world.object` is the target. The scene stays open.

    Args:
        scene: the target's scene; its world may hold other objects.
        estimator: the target category's estimator.
        seed: seeds the loop's depth noise, mask errors and IK restarts.
        config: episode parameters. planner: the planner factory (default `GraspPlanner`).
        observer: optional hooks (see `EpisodeObserver`).
        mask_errors: the instance-mask error model of every observation (None: the exact mask).

    Raises:
        ValueError: the category has no grasp rule.
    """
    cfg = config if config is not None else EpisodeConfig()
    t0 = time.perf_counter()
    result = _Episode(scene, estimator, int(seed), False, observer, cfg, planner or GraspPlanner, mask_errors).run()
    result.timings["total"] = time.perf_counter() - t0
    _call(observer, "on_outcome", result)
    return result


class _Episode:
    def __init__(self, scene: EpisodeScene, estimator: Estimator, seed: int, disturb: bool, observer: Any,
                 config: EpisodeConfig, planner: PlannerFactory, mask_errors: MaskErrorConfig | None = None):
        self.scene = scene
        self.mask_errors = mask_errors
        self.estimator = estimator
        self.seed = seed
        self.disturb = disturb
        self.disturbed = False
        self.observer = observer
        self.cfg = config
        self.timings: dict[str, float] = defaultdict(float)
        self.info: dict[str, float] = {"instance_id": float(scene.instance.instance_id)}
        self.noise_rng = make_rng("episode-noise", scene.spec.name, seed)
        self.push_rng = make_rng("episode-disturb", scene.spec.name, seed)
        step_cb: Callable[[Controller], None] | None = None
        if observer is not None and getattr(observer, "on_step", None) is not None:
            step_cb = observer.on_step
        self.ctl = Controller(scene.robot, shared_ik(), rng=make_rng("episode-ik", scene.spec.name, seed),
                              config=config.controller, step_callback=step_cb,
                              forbidden_bodies=[scene.world.table_id])
        # The planner sees the arm through a model (same IK and RNG as the controller), not the simulator.
        self.arm = ArmModel.of_controller(self.ctl)
        self.planner = planner(scene.spec.name, self.arm, config.planner, config.success)
        self.observations = 0
        self.last_estimate: ObjectEstimate | None = None
        self.last_observation: Observation | None = None  # the view `last_estimate` came from
        self.first_points: int | None = None  # object points in the first view, nothing in the way
        self.plan_estimate: ObjectEstimate | None = None  # the estimate the current plan was made from
        self.start_state: float | None = None  # open tasks: the target joint's first estimated state
        self.regrasps = 0

    # Perception -------------------------------------------------------------------------------

    def perceive(self) -> tuple[Observation, ObjectEstimate]:
        t = time.perf_counter()
        obs = observe(self.scene, self.noise_rng, self.cfg.noise, time=self.ctl.time, mask_errors=self.mask_errors)
        self.timings["observe"] += time.perf_counter() - t
        self.observations += 1
        if self.first_points is None:
            self.first_points = obs.num_points
        _call(self.observer, "on_observation", obs)
        t = time.perf_counter()
        try:
            raw = self.estimator.estimate(obs)
            west = to_world(raw, obs.T_world_cam)
        except HiddenObjectError as exc:
            if self.last_estimate is None:
                raise _Stop(Reason.ESTIMATOR_ERROR, str(exc)) from None
            # The arm hides the object (a side grasp's hand at the pre-grasp): nothing new to
            # see, so the loop goes on with the latest estimate.
            self.info["hidden_observations"] = self.info.get("hidden_observations", 0.0) + 1.0
            return obs, self.last_estimate
        except EstimatorError as exc:
            raise _Stop(Reason.ESTIMATOR_ERROR, str(exc)) from None
        except Exception as exc:  # a broken estimator must not crash a benchmark
            raise _Stop(Reason.ESTIMATOR_ERROR, f"{type(exc).__name__}: {exc}") from None
        finally:
            self.timings["estimate"] += time.perf_counter() - t
        _call(self.observer, "on_estimate", raw, west)
        self.last_estimate = west
        self.last_observation = obs
        return obs, west

    def perceive_consensus(self) -> tuple[Observation, ObjectEstimate]:
        """`consensus_views` views from where the arm stands, and the medoid of their estimates.

        Flow6D samples its flows from noise, so two views of an unmoved cabinet can disagree by
        3 cm or, rarely, by a quarter turn; the medoid (the estimate nearest the others in root
        position plus `consensus_rad_m` metres per radian) is robust to one outlier in three
        and stays a real estimate (its parts and joints consistent).
        """
        views = [self.perceive() for _ in range(self.cfg.consensus_views)]
        return views[medoid_index(np.stack([w.T_world_part[0] for _, w in views]), self.cfg.consensus_rad_m)]

    # Main loop --------------------------------------------------------------------------------

    def run(self) -> EpisodeResult:
        t_run = time.perf_counter()
        _call(self.observer, "on_start", self.scene)
        reset = getattr(self.estimator, "reset", None)
        if callable(reset):
            reset()  # an estimator that keeps state across views (tracking) starts from scratch
        self.ctl.set_timeout(self.cfg.time_budget)
        world = self.scene.world
        self.initial_states = world.joint_states()
        try:
            reason, detail = self._loop()
        except _Stop as stop:
            reason, detail = stop.reason, stop.detail
        if self.regrasps and reason is not Reason.SUCCESS and self.scene.target_joint is not None:
            # A regrasp that found no grasp leaves the part where the earlier ones put it, let go:
            # that opening is judged like any other.
            reason, detail = self._open_success(self.scene.target_joint, (reason, detail))
        self.timings["run"] = time.perf_counter() - t_run
        self.info.update(sim_time=self.ctl.time, observations=float(self.observations))
        tracked = getattr(self.estimator, "tracked_views", None)
        if tracked is not None:
            self.info["tracked_views"] = float(tracked)
        if self.scene.task == "open" and self.scene.target_joint is not None:
            j = self.scene.target_joint
            self.info.update(joint_initial=float(self.initial_states[j]), joint_final=float(world.joint_states()[j]))
        self.info["tilt_deg"] = self.scene.object_tilt_deg()
        if self.scene.neighbours:
            self.info.update(self.scene.neighbour_report())
        return EpisodeResult(reason is Reason.SUCCESS, reason, self.seed, dict(self.timings), detail, self.info)

    def _loop(self) -> tuple[Reason, str]:
        exclude: list[str] = []
        last = (Reason.NO_GRASP, "no plan tried")
        j = self.scene.target_joint
        for attempt in range(self.cfg.max_plans):
            self.info["plans"] = float(attempt + 1)
            obs, west = self.perceive_consensus()
            if j is not None and self.start_state is None:
                self.start_state = float(west.joint_state[j]) if len(west.joint_state) > j else None
            t = time.perf_counter()
            self.plan_estimate = west
            plan = self.planner(obs, west, joint=j, exclude=tuple(exclude), start_state=self.start_state)
            self.timings["plan"] += time.perf_counter() - t
            if isinstance(plan, PlanFailure):
                _call(self.observer, "on_plan_failure", plan, tuple(exclude))
                return plan.reason, plan.detail if attempt == 0 else f"{plan.detail} (after: {last[1]})"
            _call(self.observer, "on_plan", plan)
            try:
                return self._execute(plan)
            except _Replan as rp:
                last = (rp.reason, rp.detail)
                if rp.exclude:
                    exclude.append(rp.exclude)
                self._back_off(clear_view=rp.regrasp)
        return last

    def _phase(self, phase: Phase) -> MotionResult:
        result = self.ctl.run_phase(phase)
        _call(self.observer, "on_phase", phase.name, result)
        return result

    def _moved(self, west: ObjectEstimate, plan: GraspPlan) -> str | None:
        """Why the planned grasp no longer fits the new estimate, or None."""
        c = plan.candidate
        T_new = west.T_world_part[c.part] @ plan.T_part_tcp
        dt = float(np.linalg.norm(T_new[:3, 3] - c.T_world_tcp[:3, 3]))
        if self.scene.task != "open":
            limit = self.cfg.replan_translation
        else:
            limit = self.cfg.replan_translation_push if plan.push else self.cfg.replan_translation_open
        if dt > limit:
            return f"target moved {dt * 100:.1f} cm"
        if not self.scene.spec.symmetric:
            da = float(rotation_angle_deg(T_new[:3, :3], c.T_world_tcp[:3, :3]))
            if da > self.cfg.replan_rotation_deg:
                return f"target turned {da:.0f} deg"
        return None

    def _execute(self, plan: GraspPlan) -> tuple[Reason, str]:
        """Run the plan's phases in order, each by its kind, then the checks of its role (and,
        after a close, whether something is held); then, open tasks, the opening motion."""
        table = self.scene.world.table_id
        closed = False  # past the grasp, a motion that fails ends the episode rather than re-plans
        hold: MotionResult | None = None
        for phase in plan.plan.phases:
            # Flat objects are pinched with the fingertips brushing the table: allowed from the approach on.
            if phase.role is PhaseRole.APPROACH and plan.table_contact:
                self.ctl.forbidden_bodies.discard(table)
            result = self._executor(phase.kind)(phase, plan)
            if not result.ok:
                if result.reason in (Reason.IK_FAILURE, Reason.UNREACHABLE) and not closed and phase.kind in (
                        PhaseKind.MOVE, PhaseKind.LINEAR):
                    raise _Replan(result.detail, exclude=plan.candidate.label, reason=result.reason)
                if result.reason in (Reason.STUCK, Reason.COLLISION) and phase.kind is PhaseKind.MOVE:
                    # The free motion is not collision-checked against the object: try another grasp.
                    raise _Replan(result.detail, exclude=plan.candidate.label, reason=result.reason)
                raise _Stop(result.reason, result.detail)
            if phase.kind is PhaseKind.CLOSE:
                closed = True
                self._check_grasp(plan)
            elif phase.kind is PhaseKind.HOLD:
                hold = result
            if phase.role is PhaseRole.PREGRASP:
                self._at_pregrasp(plan)
            elif phase.role is PhaseRole.LIFT:
                self.perceive()  # closed loop: the lifted object, as the estimator now sees it
                if not self.scene.robot.grasped(self.scene.body_id):
                    raise _Stop(Reason.SLIP, "the object left the fingers during the lift")
        if self.scene.task == "pick":
            self.ctl.forbidden_bodies.add(table)
            if hold is None:  # the success window is the episode's, whatever the plan holds
                hold = self._hold(None, plan)
            return hold.reason, hold.detail
        return self._actuate(plan)

    def _executor(self, kind: PhaseKind) -> Callable[[Phase | None, GraspPlan], MotionResult]:
        """How a phase of this kind runs: the controller, except the checked free motion and the hold."""
        return {PhaseKind.MOVE: self._move, PhaseKind.HOLD: self._hold}.get(kind, self._controlled)

    def _controlled(self, phase: Phase, plan: GraspPlan) -> MotionResult:
        return self._phase(phase)

    def _move(self, phase: Phase, plan: GraspPlan) -> MotionResult:
        if plan.q_first is None:
            return self._phase(phase)
        if plan.q_way is not None and len(plan.q_way):  # the path the planner searched and checked
            ends = np.concatenate([[self.scene.robot.joint_positions()], plan.q_way, [plan.q_first]])
            # A path is timed with equal time per segment: in equal steps, its longest segment does
            # not set the pace of the rest (a 4-segment search path took 15 s that way).
            result = self.ctl.follow_path(densify(ends, SEARCHED_PATH_STEP))
        else:
            result = self.ctl.move_to_q(plan.q_first)  # the configuration the planner checked
        if not result.ok:
            result.detail = f"phase {phase.name!r}: {result.detail}"
        _call(self.observer, "on_phase", phase.name, result)
        return result

    def _check_grasp(self, plan: GraspPlan) -> None:
        """After closing: something must be between the fingers, else another grasp is tried."""
        body = self.scene.body_id
        link = None
        if self.scene.task == "open":
            link = self.scene.world.object.part_links[plan.candidate.part]
        if not plan.push and not self.scene.robot.grasped(body, link):
            raise _Replan(f"grasp {plan.candidate.label} closed on nothing (width {self.scene.robot.width() * 1000:.0f} mm)",
                          exclude=plan.candidate.label, reason=Reason.EMPTY_GRASP)

    def _at_pregrasp(self, plan: GraspPlan) -> None:
        """Look again in front of the grasp (after a push, with `--disturb`); re-plan if the target moved."""
        if self.disturb and not self.disturbed:
            self._displace()
        obs, west = self.perceive_consensus()
        why = self._moved(west, plan)
        if why is not None and obs.num_points < self.cfg.occluded_fraction * self.first_points:
            # The hand hides much of the object: the re-estimate jumps (4 to 10 cm on
            # scissors and laptop lids) though nothing moved, so the plan stands.
            self.info["occluded_pregrasp"] = self.info.get("occluded_pregrasp", 0.0) + 1.0
            why = None
        if why is not None:
            raise _Replan(f"re-planned at the pre-grasp: {why}")

    def _back_off(self, clear_view: bool = False) -> None:
        """After an abandoned grasp: open, and back off along the approach axis (best effort).

        `clear_view` (a regrasp) also lifts the hand, withdraws it towards the robot and, where
        that way is clear, returns the arm home, so the next view of the part is not half
        hidden: with the hand beside a lid, its estimated state was 0.3 rad short.
        """
        table = self.scene.world.table_id
        self.ctl.forbidden_bodies.discard(table)
        self.ctl.open_gripper()
        T = self.ctl.T_world_tcp_of(self.scene.robot.joint_positions())
        self.ctl.move_linear(retreat(T, back_off_distance(T, clear_view, self.cfg)))
        self.ctl.forbidden_bodies.add(table)
        if clear_view:
            # Up, then level towards the robot, then home if the way there misses what the last
            # view showed: a joint-space move home from beside a door swept the hand through it
            # (doors pushed 4.5 and 26 deg shut). From where the arm stops, the next plan's free
            # motion is checked against the points as every free motion is.
            robot = self.scene.robot
            T = self.ctl.T_world_tcp_of(robot.joint_positions())
            for dz in (0.10, 0.05):  # the highest lift that is reachable
                if self.ctl.move_linear(raised(T, dz)).ok:
                    break
            T = self.ctl.T_world_tcp_of(robot.joint_positions())
            self.ctl.move_linear(withdrawn(T, robot.T_world_base, self.cfg.back_off_distance))
            if self._clear_way_home():
                self.ctl.move_to_q(robot.home_q)

    def _clear_way_home(self) -> bool:
        """Whether the joint-space move home keeps the open hand and the arm off the points of the
        last observation (the object's and everything else's), as a planned free motion must."""
        if self.last_observation is None:
            return True
        obs = self.last_observation
        path = np.linspace(self.scene.robot.joint_positions(), self.scene.robot.home_q, 20)
        clutter = Clutter(obs.obstacles, obs.points_world())
        hits = clutter_hits(self.arm, path, MAX_WIDTH, clutter, self.cfg.planner, True)
        return hits <= self.cfg.planner.obstacle_tolerance

    # Pick -------------------------------------------------------------------------------------

    def _hold(self, phase: Phase | None, plan: GraspPlan) -> MotionResult:
        """The pick's success window: hold for the success rule's `hold_time`, then judge.

        The result is ok only if the object stayed `pick_height` up and in the fingers.
        """
        success = self.cfg.success
        robot, body = self.scene.robot, self.scene.body_id
        lowest = np.inf
        steps = int(round(success.hold_time / 0.1))
        for _ in range(steps):
            r = self.ctl.wait(0.1)
            if not r.ok:
                return r
            lowest = min(lowest, self.scene.object_bottom())
        self.info["hold_min_height"] = float(lowest)
        _call(self.observer, "on_phase", "hold" if phase is None else phase.name,
              MotionResult(True, Reason.SUCCESS, "", success.hold_time, width=robot.width()))
        if not robot.grasped(body):
            return MotionResult(False, Reason.SLIP, f"the object slipped out while held (lowest {lowest * 100:.1f} cm)")
        if not held(lowest, success):
            return MotionResult(False, Reason.SLIP, f"object only {lowest * 100:.1f} cm above the table "
                                                    f"(needs {success.pick_height * 100:.0f})")
        return MotionResult(True, Reason.SUCCESS,
                            f"held {lowest * 100:.1f} cm above the table for {success.hold_time:.0f} s")

    # Open -------------------------------------------------------------------------------------

    def _actuate(self, plan: GraspPlan) -> tuple[Reason, str]:
        cfg = self.cfg
        pcfg = self.cfg.planner
        j = int(plan.joint)
        scene = self.scene
        robot, body = scene.robot, scene.body_id
        link = scene.world.object.part_links[plan.candidate.part]
        target = float(plan.target_state)
        typ = scene.spec.joints[j].type
        step = pcfg.arc_step if typ == "revolute" else pcfg.line_step
        failure: tuple[Reason, str] | None = None
        state0: float | None = None
        axis, origin = self.plan_estimate.joint_axis[j], self.plan_estimate.joint_origin[j]
        seen: list[tuple[float, float]] = []  # (estimated state, motion commanded until then)
        moved = 0.0  # joint motion commanded so far
        for k in range(cfg.max_actuation_segments):
            _, west = self.perceive()
            seen.append((float(west.joint_state[j]), moved))
            # With the hand over the part a single estimate can be 0.3 rad off: the state is the
            # median of the last three estimates, each carried forward by the motion commanded
            # since, and the goal counts as reached only when the commanded motion agrees.
            state = float(np.median([s + moved - m for s, m in seen[-3:]]))
            state0 = state if state0 is None else state0
            todo = target - min(state, state0 + moved)
            if todo <= 0.25 * step:
                break
            # The hand goes on from where it is, about the hinge (or along the slide) where the
            # plan saw it: the base does not move, and its re-estimate with the hand in view
            # wanders by centimetres, so the estimates only track the joint's state. (A pushed
            # lid resting on the fingers follows them; following its re-estimated pose instead
            # made the hand jump between segments.)
            T_now = self.ctl.T_world_tcp_of(robot.joint_positions())
            if cfg.actuation_axis == "latest":
                axis, origin = west.joint_axis[j], west.joint_origin[j]
            amount = min(step, todo)
            T_next = hand_motion(typ, axis, origin, amount, T_now, plan.follow)
            moved += amount
            # The segment runs from re-estimates, not along the planned arc: held to the
            # planner's test of the links against the table, it stops short where it would touch.
            result = self.ctl.move_linear(T_next, path_check=self._links_check)
            _call(self.observer, "on_phase", f"actuate{k}", result)
            if not result.ok:
                failure = (result.reason, f"actuation segment {k}: {result.detail}")
                break
            if not plan.push and not robot.grasped(body, link):
                failure = (Reason.SLIP, f"the handle left the fingers in actuation segment {k}")
                break
        else:
            failure = (Reason.TIMEOUT, f"joint not at its target after {cfg.max_actuation_segments} segments")
        self.info["joint_held"] = float(scene.world.joint_states()[j])
        if plan.partial or (failure is not None and failure[0] in (Reason.IK_FAILURE, Reason.UNREACHABLE, Reason.SLIP)):
            # The arm ran out of reach before the goal, or the handle slipped out of the fingers
            # (the hand's arc about the estimated hinge drifts off the door's): let go and grasp
            # the part where it now is.
            _, west = self.perceive()
            enough = plan.sufficient_state if plan.sufficient_state is not None else target
            progress = float(west.joint_state[j]) - state0 if state0 is not None else 0.0
            if float(west.joint_state[j]) < enough and progress > 0.25 * step and self.regrasps < cfg.max_regrasps:
                self.regrasps += 1
                self.info["regrasps"] = float(self.regrasps)
                raise _Replan(f"regrasp {self.regrasps} at joint state {float(west.joint_state[j]):.2f}",
                              reason=failure[0] if failure is not None else Reason.TIMEOUT, regrasp=True)
        self._release(plan)
        return self._open_success(j, failure)

    def _links_check(self, path: np.ndarray) -> str | None:
        return None if links_clear(self.arm, path, self.cfg.planner) else TABLE_TOUCH

    def _release(self, plan: GraspPlan) -> None:
        """Let go and back off along the approach axis (best effort: a failure here is not the task's)."""
        self.ctl.open_gripper()
        T = self.ctl.T_world_tcp_of(self.scene.robot.joint_positions())
        self.ctl.move_linear(retreat(T, self.cfg.planner.retreat_distance))
        self.ctl.wait(0.3)

    def _open_success(self, j: int, failure: tuple[Reason, str] | None) -> tuple[Reason, str]:
        success = self.cfg.success
        spec = self.scene.spec.joints[j]
        q0 = float(self.initial_states[j])
        q1 = float(self.scene.world.joint_states()[j])
        need = required_opening(spec.type, spec.upper - q0, success)
        unit, scale = ("deg", np.degrees(1.0)) if spec.type == "revolute" else ("cm", 100.0)
        progress = f"opened {(q1 - q0) * scale:.1f} {unit} of the {need * scale:.1f} needed"
        tilt = self.scene.object_tilt_deg()
        if tilt > success.max_tilt_deg:
            return Reason.COLLISION, f"object knocked over ({tilt:.0f} deg tilt); {progress}"
        if opened(spec.type, q0, q1, spec.upper, success):
            return Reason.SUCCESS, progress
        if failure is not None:  # (judged once already when a regrasp's opening ended the episode)
            return failure[0], failure[1] if failure[1].endswith(progress) else f"{failure[1]}; {progress}"
        return Reason.TIMEOUT, f"actuation ended short: {progress}"

    # Disturbance ------------------------------------------------------------------------------

    def _displace(self) -> None:
        """Move the object while the arm waits at the pre-grasp (someone nudged it)."""
        cfg, scene, rng = self.cfg, self.scene, self.push_rng
        self.disturbed = True
        world = scene.world
        T = world.object_pose()
        pick = scene.task == "pick"
        lo, hi = cfg.disturb_shift if pick else cfg.disturb_shift_open
        yaw_max = cfg.disturb_yaw if pick else cfg.disturb_yaw_open
        a = rng.uniform(-np.pi, np.pi)
        d = rng.uniform(lo, hi)
        xy = T[:2, 3] + d * np.array([np.cos(a), np.sin(a)])
        world.slide_on_table(xy, rng.uniform(-yaw_max, yaw_max))
        self.info["disturb_shift"] = float(d)
        self.ctl.wait(0.3)


__all__ = ["EpisodeConfig", "EpisodeObserver", "ObserverGroup", "run_episode", "run_attempt", "shared_ik", "back_off_distance"]
