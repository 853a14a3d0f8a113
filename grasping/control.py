"""Joint-space and straight-line Cartesian motion of the Panda, executed step by step in PyBullet.

Every motion is a path q(s), s in [0, 1], timed by a minimum-jerk profile
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (zero velocity and acceleration at both ends), with the
duration chosen so no joint exceeds the velocity and acceleration caps. At each control step the
arm's position motors get q(t) and the feed-forward velocity dq/dt; then the simulation steps and
the optional `step_callback(controller)` runs, so an episode loop can render or log at every step
without this module knowing who listens. Motions end with a `MotionResult` that says why they
stopped.

The control period is the client's physics time step (read from the client, so the two cannot
disagree); the project uses 1/240 s.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from grasping.ik import IKResult, PandaIK
from grasping.robot import MAX_WIDTH, Panda
from grasping.types import Phase, PhaseKind, Plan, Reason
from sim.geometry import invert_transform, make_transform, matrix_to_quat, quat_to_matrix, rotation_angle_deg

StepCallback = Callable[["Controller"], None]

# Peak of ds/dtau and |d2s/dtau2| of the minimum-jerk profile on [0, 1].
_MINJERK_PEAK_VEL = 1.875
_MINJERK_PEAK_ACC = 10.0 / np.sqrt(3.0)


def min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk time scaling: tau in [0, 1] -> (s, ds/dtau), both (...,)."""
    tau = np.clip(np.asarray(tau, dtype=np.float64), 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    return s, ds


def slerp_poses(T_a: np.ndarray, T_b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(4, 4), (4, 4), (K,) in [0, 1] -> (K, 4, 4): straight line in position, slerp in rotation."""
    s = np.asarray(s, dtype=np.float64)
    qa, qb = matrix_to_quat(T_a[:3, :3]), matrix_to_quat(T_b[:3, :3])
    if np.dot(qa, qb) < 0:  # take the short way round
        qb = -qb
    theta = np.arccos(np.clip(np.dot(qa, qb), -1.0, 1.0))
    if theta < 1e-9:
        quats = np.broadcast_to(qa, s.shape + (4,))
    else:
        wa = np.sin((1 - s) * theta) / np.sin(theta)
        wb = np.sin(s * theta) / np.sin(theta)
        quats = wa[:, None] * qa + wb[:, None] * qb
    pos = (1 - s)[:, None] * T_a[:3, 3] + s[:, None] * T_b[:3, 3]
    return make_transform(quat_to_matrix(quats), pos)


@dataclass
class ControllerConfig:
    """Motion limits, tolerances and time budgets (sim seconds)."""

    # Joint-space timing (the Panda's own limits are 2.175 to 2.61 rad/s; we stay well under).
    max_joint_velocity: float = 1.0  # rad/s
    max_joint_acceleration: float = 4.0  # rad/s^2
    min_duration: float = 0.1  # s, even for tiny motions
    # Straight lines
    cartesian_speed: float = 0.15  # m/s, peak TCP speed
    cartesian_angular_speed: float = 1.0  # rad/s, peak TCP rotation speed
    cartesian_step: float = 0.005  # m between IK waypoints
    cartesian_angle_step: float = 0.05  # rad between IK waypoints
    max_waypoint_jump: float = 0.2  # rad; a larger joint change between waypoints is a discontinuity
    # Tracking
    goal_tolerance: float = 0.005  # rad, largest joint error at which a motion has arrived
    stuck_tolerance: float = 0.15  # rad, tracking error at which the arm is considered blocked
    settle_time: float = 1.0  # s allowed after the trajectory ends to reach goal_tolerance
    # Gripper
    gripper_timeout: float = 2.0  # s
    gripper_still_speed: float = 0.002  # m/s per finger below which the fingers have stopped
    gripper_still_time: float = 0.1  # s the fingers must stay still
    # Whole-motion budget: a single motion planned longer than this is refused.
    max_motion_duration: float = 15.0

    def __post_init__(self) -> None:
        positive = {
            "max_joint_velocity": self.max_joint_velocity,
            "max_joint_acceleration": self.max_joint_acceleration,
            "cartesian_speed": self.cartesian_speed, "cartesian_angular_speed": self.cartesian_angular_speed,
            "cartesian_step": self.cartesian_step, "cartesian_angle_step": self.cartesian_angle_step,
            "max_waypoint_jump": self.max_waypoint_jump, "goal_tolerance": self.goal_tolerance,
            "stuck_tolerance": self.stuck_tolerance, "gripper_timeout": self.gripper_timeout,
            "max_motion_duration": self.max_motion_duration,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"{name} must be > 0. Got {value}.")
        if self.stuck_tolerance <= self.goal_tolerance:
            raise ValueError(
                "stuck_tolerance must exceed goal_tolerance. "
                f"Got {self.stuck_tolerance} <= {self.goal_tolerance}."
            )


@dataclass
class MotionResult:
    """How a motion ended.

    Attributes:
        ok: it reached its goal.
        reason: `Reason.SUCCESS` or why it stopped.
        detail: human-readable specifics.
        duration: simulated seconds spent.
        q_error: largest joint error (rad) to the goal at the end (0 for gripper actions).
        width: gripper width at the end, metres.
    """

    ok: bool
    reason: Reason
    detail: str = ""
    duration: float = 0.0
    q_error: float = 0.0
    width: float = 0.0
    info: dict[str, float] = field(default_factory=dict)


def plan_line(q_start: np.ndarray, T_world_goal: np.ndarray, fk: Callable[[np.ndarray], np.ndarray],
              solve_ik: Callable[..., IKResult], config: ControllerConfig
              ) -> tuple[np.ndarray | None, MotionResult | None]:
    """IK waypoints (K, 7) along the straight TCP line from `q_start`'s pose to `T_world_goal`.

    Each waypoint's IK starts from the previous solution (no random restarts), so the joint
    path is continuous or the line is reported as not followable. Pure: `fk` maps (7,) joints to
    a (4, 4) world TCP pose and `solve_ik(T, q_seed=, num_restarts=)` is world-frame IK, so the
    planner checks lines without a simulator and the controller follows the same ones.

    Returns:
        (path, None) on success, (None, failure) otherwise.
    """
    cfg = config
    q_start = np.asarray(q_start, dtype=np.float64)
    T_start = fk(q_start)
    T_goal = np.asarray(T_world_goal, dtype=np.float64)
    dist = float(np.linalg.norm(T_goal[:3, 3] - T_start[:3, 3]))
    angle = float(np.radians(rotation_angle_deg(T_start[:3, :3], T_goal[:3, :3])))
    K = max(2, int(np.ceil(max(dist / cfg.cartesian_step, angle / cfg.cartesian_angle_step))) + 1)
    targets = slerp_poses(T_start, T_goal, np.linspace(0.0, 1.0, K))
    path = [q_start]
    for k in range(1, K):
        res = solve_ik(targets[k], q_seed=path[-1], num_restarts=0)
        frac = 100.0 * k / (K - 1)
        if not res.success[0]:
            return None, MotionResult(
                False, Reason.IK_FAILURE,
                f"straight line leaves the IK solutions at {frac:.0f}% "
                f"({res.pos_err[0] * 1000:.1f} mm, {res.rot_err_deg[0]:.1f} deg)")
        jump = float(np.abs(res.q[0] - path[-1]).max())
        if jump > cfg.max_waypoint_jump:
            return None, MotionResult(
                False, Reason.UNREACHABLE,
                f"straight line needs a joint jump of {jump:.2f} rad at {frac:.0f}% "
                "(singularity or joint limit)")
        path.append(res.q[0])
    return np.stack(path), None


class Controller:
    """Executes motions of a `Panda` in its client, one physics step per control step.

    Args:
        robot: the robot to drive.
        ik: IK of the same robot model (targets are converted from world to base frame here).
        rng: source of IK restarts (the seed decides which solution a free motion takes).
        config: limits and tolerances.
        step_callback: called as `step_callback(controller)` after every physics step.
        forbidden_bodies: body ids the robot must not touch while moving (e.g. the table); a
            contact ends the motion with `Reason.COLLISION`. Mutable via the attribute.
    """

    def __init__(self, robot: Panda, ik: PandaIK, rng: np.random.Generator,
                 config: ControllerConfig | None = None, step_callback: StepCallback | None = None,
                 forbidden_bodies: Sequence[int] = ()) -> None:
        self.robot = robot
        self.client = robot.client
        self.ik = ik
        self.config = config if config is not None else ControllerConfig()
        self.rng = rng
        self.step_callback = step_callback
        self.forbidden_bodies = set(forbidden_bodies)
        self.dt = float(self.client.getPhysicsEngineParameters()["fixedTimeStep"])
        self.steps = 0  # physics steps taken through this controller
        self.deadline: float | None = None  # absolute sim time after which motions time out

    # ----------------------------------------------------------------------------------------
    # Stepping

    def step(self) -> None:
        """Advance physics by one control period and notify the callback."""
        self.client.stepSimulation()
        self.steps += 1
        if self.step_callback is not None:
            self.step_callback(self)

    @property
    def time(self) -> float:
        """Simulated seconds since construction (steps * dt, so it does not drift)."""
        return self.steps * self.dt

    def set_timeout(self, seconds: float | None) -> None:
        """Make every motion fail with TIMEOUT once `seconds` of sim time pass from now (None: off)."""
        self.deadline = None if seconds is None else self.time + float(seconds)

    def _check(self, q_cmd: np.ndarray) -> tuple[Reason, str] | None:
        """Failure checks after a step: deadline, forbidden contacts, tracking error."""
        if self.deadline is not None and self.time > self.deadline:
            return Reason.TIMEOUT, f"episode time budget ran out at t={self.time:.2f}s"
        for body in self.forbidden_bodies:
            links = self.robot.links_in_contact(body) - {-1}  # the base is mounted: it may touch
            if links:
                return Reason.COLLISION, f"robot links {sorted(links)} touched body {body}"
        err = float(np.abs(self.robot.joint_positions() - q_cmd).max())
        if err > self.config.stuck_tolerance:
            return Reason.STUCK, f"tracking error {err:.3f} rad exceeds {self.config.stuck_tolerance}"
        return None

    def wait(self, seconds: float) -> MotionResult:
        """Step for `seconds` keeping the current arm and gripper commands."""
        t0 = self.time
        n = int(round(seconds / self.dt))
        for _ in range(n):
            self.step()
            if self.deadline is not None and self.time > self.deadline:
                return MotionResult(False, Reason.TIMEOUT, "episode time budget ran out while waiting",
                                    self.time - t0, width=self.robot.width())
        return MotionResult(True, Reason.SUCCESS, "", self.time - t0, width=self.robot.width())

    # ----------------------------------------------------------------------------------------
    # IK in the world frame

    def solve_ik(self, T_world_tcp: np.ndarray, q_seed: np.ndarray | None = None,
                 num_restarts: int | None = None) -> IKResult:
        """IK for (4, 4) or (N, 4, 4) world targets; the seed defaults to the current joints."""
        T_base_tcp = invert_transform(self.robot.T_world_base) @ np.asarray(T_world_tcp, dtype=np.float64)
        q_seed = self.robot.joint_positions() if q_seed is None else q_seed
        return self.ik.solve(T_base_tcp, q_seed=q_seed, rng=self.rng, num_restarts=num_restarts)

    def T_world_tcp_of(self, q: np.ndarray) -> np.ndarray:
        """(..., 7) -> (..., 4, 4) TCP pose by the IK model's FK."""
        return self.robot.T_world_base @ self.ik.fk(q)

    # ----------------------------------------------------------------------------------------
    # Motions

    def move_to_q(self, q_goal: np.ndarray) -> MotionResult:
        """Minimum-jerk joint-space motion from the current configuration to `q_goal` (7,)."""
        q_goal = np.asarray(q_goal, dtype=np.float64)
        if not self.ik.within_limits(q_goal):
            return MotionResult(False, Reason.UNREACHABLE, "goal configuration outside the joint limits")
        q_start = self.robot.joint_positions()
        return self.follow_path(np.stack([q_start, q_goal]))

    def move_to_pose(self, T_world_tcp: np.ndarray) -> MotionResult:
        """Free joint-space motion to the IK solution nearest the current joints.

        Args:
            T_world_tcp: (4, 4) target, or (N, 4, 4) equivalent alternatives (e.g. a grasp and
                its copy turned by pi about the approach axis, which a parallel gripper cannot
                tell apart); the reachable one nearest the current joints is taken.
        """
        res = self.solve_ik(T_world_tcp)
        if not res.success.any():
            best = int(np.argmin(res.pos_err))
            return MotionResult(
                False, Reason.IK_FAILURE,
                f"no IK solution (best: {res.pos_err[best] * 1000:.1f} mm, {res.rot_err_deg[best]:.1f} deg)")
        q_now = self.robot.joint_positions()
        dist = np.where(res.success, np.linalg.norm(res.q - q_now, axis=1), np.inf)
        return self.move_to_q(res.q[int(np.argmin(dist))])

    def plan_linear(self, T_world_goal: np.ndarray, q_start: np.ndarray | None = None
                    ) -> tuple[np.ndarray | None, MotionResult | None]:
        """IK waypoints (K, 7) along the straight TCP line from `q_start`'s pose (default: the
        current joints) to `T_world_goal`; see `plan_line`."""
        q_start = self.robot.joint_positions() if q_start is None else np.asarray(q_start, dtype=np.float64)
        return plan_line(q_start, T_world_goal, self.T_world_tcp_of, self.solve_ik, self.config)

    def nearest_alternative(self, T_world_goals: np.ndarray) -> np.ndarray:
        """(N, 4, 4) alternatives -> the (4, 4) one whose orientation is nearest the current TCP's.

        A straight line to the "other" twin of a symmetric grasp would turn the hand by pi on
        the way, so lines pick their goal by orientation rather than by joint distance.
        """
        T = np.asarray(T_world_goals, dtype=np.float64).reshape(-1, 4, 4)
        T_now = self.T_world_tcp_of(self.robot.joint_positions())
        angle = rotation_angle_deg(np.broadcast_to(T_now[:3, :3], T[:, :3, :3].shape), T[:, :3, :3])
        return T[int(np.argmin(angle))]

    def move_linear(self, T_world_goal: np.ndarray,
                    path_check: Callable[[np.ndarray], str | None] | None = None) -> MotionResult:
        """Straight-line TCP motion (position linear, orientation slerp) to `T_world_goal`.

        Args:
            T_world_goal: (4, 4) goal, or (N, 4, 4) equivalent alternatives of which the one
                nearest the current orientation is taken (see `nearest_alternative`).
            path_check: called with the planned joint path (K, 7) before it runs; a message
                back refuses it (UNREACHABLE, the arm does not move).
        """
        T_world_goal = self.nearest_alternative(T_world_goal)
        path, failure = self.plan_linear(T_world_goal)
        if failure is not None:
            return failure
        refusal = path_check(path) if path_check is not None else None
        if refusal is not None:
            return MotionResult(False, Reason.UNREACHABLE, refusal)
        T_start = self.T_world_tcp_of(path[0])
        dist = float(np.linalg.norm(T_world_goal[:3, 3] - T_start[:3, 3]))
        angle = float(np.radians(rotation_angle_deg(T_start[:3, :3], T_world_goal[:3, :3])))
        # The TCP covers `dist` over s in [0, 1] at peak speed dist * 1.875 / T.
        min_T = _MINJERK_PEAK_VEL * max(dist / self.config.cartesian_speed,
                                        angle / self.config.cartesian_angular_speed)
        return self.follow_path(path, min_duration=min_T)

    def duration_for(self, path: np.ndarray, min_duration: float = 0.0) -> float:
        """Shortest minimum-jerk duration (s) that keeps every joint within the caps on `path` (K, 7).

        The path is traversed with s uniform over its K waypoints, so dq/ds on a segment is
        (K - 1) * (q_{k+1} - q_k) and the joint velocity peaks at max|dq/ds| * 1.875 / T.
        """
        cfg = self.config
        slope = float(np.abs(np.diff(path, axis=0)).max() * (len(path) - 1)) if len(path) > 1 else 0.0
        T_vel = _MINJERK_PEAK_VEL * slope / cfg.max_joint_velocity
        T_acc = np.sqrt(_MINJERK_PEAK_ACC * slope / cfg.max_joint_acceleration)
        return max(cfg.min_duration, min_duration, T_vel, T_acc)

    def follow_path(self, path: np.ndarray, min_duration: float = 0.0) -> MotionResult:
        """Execute a joint path (K, 7), K >= 2, timed by minimum jerk, then settle at its end."""
        cfg = self.config
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 7 or len(path) < 2:
            raise ValueError(f"path must be (K >= 2, 7). Got {path.shape}.")
        T = self.duration_for(path, min_duration)
        if T > cfg.max_motion_duration:
            return MotionResult(False, Reason.TIMEOUT,
                                f"motion would take {T:.1f}s > {cfg.max_motion_duration}s")
        t0 = self.time
        n_seg = len(path) - 1
        n_steps = int(np.ceil(T / self.dt))
        for k in range(1, n_steps + 1):
            s, ds = min_jerk(k * self.dt / T)
            x = float(s) * n_seg
            i = min(int(x), n_seg - 1)
            frac = x - i
            q_cmd = path[i] + frac * (path[i + 1] - path[i])
            qd_cmd = (path[i + 1] - path[i]) * n_seg * float(ds) / T
            self.robot.command_arm(q_cmd, qd_cmd)
            self.step()
            failure = self._check(q_cmd)
            if failure is not None:
                return self._fail(failure, t0, path[-1])
        # Settle: hold the final target until the arm is there.
        q_goal = path[-1]
        self.robot.command_arm(q_goal)
        settle_end = self.time + cfg.settle_time
        while True:
            err = float(np.abs(self.robot.joint_positions() - q_goal).max())
            if err < cfg.goal_tolerance:
                return MotionResult(True, Reason.SUCCESS, "", self.time - t0, err, self.robot.width())
            if self.time >= settle_end:
                return MotionResult(False, Reason.STUCK,
                                    f"arm did not settle: joint error {err:.3f} rad after {cfg.settle_time}s",
                                    self.time - t0, err, self.robot.width())
            self.step()
            failure = self._check(q_goal)
            if failure is not None:
                return self._fail(failure, t0, q_goal)

    def _fail(self, failure: tuple[Reason, str], t0: float, q_goal: np.ndarray) -> MotionResult:
        # Freeze the arm where it is, so a blocked arm stops pushing after the motion is abandoned.
        q_now = self.robot.joint_positions()
        self.robot.command_arm(q_now)
        err = float(np.abs(q_now - q_goal).max())
        return MotionResult(False, failure[0], failure[1], self.time - t0, err, self.robot.width())

    # ----------------------------------------------------------------------------------------
    # Gripper

    def _run_gripper(self, t0: float) -> MotionResult:
        cfg = self.config
        still_needed = max(1, int(round(cfg.gripper_still_time / self.dt)))
        still = 0
        while self.time - t0 < cfg.gripper_timeout:
            self.step()
            if self.deadline is not None and self.time > self.deadline:
                return MotionResult(False, Reason.TIMEOUT, "episode time budget ran out in the gripper",
                                    self.time - t0, width=self.robot.width())
            speeds = np.abs([s[1] for s in self.client.getJointStates(
                self.robot.uid, self.robot.finger_joints.tolist())])
            still = still + 1 if speeds.max() < cfg.gripper_still_speed else 0
            if still >= still_needed:
                return MotionResult(True, Reason.SUCCESS, "", self.time - t0, width=self.robot.width())
        return MotionResult(False, Reason.TIMEOUT, f"fingers still moving after {cfg.gripper_timeout}s",
                            self.time - t0, width=self.robot.width())

    def open_gripper(self, width: float = MAX_WIDTH) -> MotionResult:
        """Open (or pre-shape) to `width` metres and wait until the fingers stop."""
        t0 = self.time
        self.robot.open_gripper(width)
        return self._run_gripper(t0)

    def close_gripper(self, force: float | None = None) -> MotionResult:
        """Force-limited close; ends when the fingers stop. `width` in the result is the readout.

        Whether something is held is the caller's check (`Panda.grasped(body)`): a gripper that
        closes on nothing also ends `ok`, with a width near 0.
        """
        t0 = self.time
        self.robot.close_gripper(force)
        return self._run_gripper(t0)

    # ----------------------------------------------------------------------------------------
    # Plans

    def run_phase(self, phase: Phase) -> MotionResult:
        """Execute one `Phase`; the result's detail names the phase on failure."""
        if phase.kind is PhaseKind.MOVE:
            result = self.move_to_pose(phase.T_world_tcp)
        elif phase.kind is PhaseKind.LINEAR:
            result = self.move_linear(phase.T_world_tcp)
        elif phase.kind is PhaseKind.OPEN:
            result = self.open_gripper(phase.width)
        elif phase.kind is PhaseKind.CLOSE:
            result = self.close_gripper()
        elif phase.kind is PhaseKind.HOLD:
            result = self.wait(phase.duration)
        else:  # pragma: no cover - PhaseKind is closed
            raise ValueError(f"unknown phase kind {phase.kind!r}")
        if not result.ok:
            result.detail = f"phase {phase.name!r}: {result.detail}"
        return result

    def run_plan(self, plan: Plan, on_phase: Callable[[Phase, MotionResult], None] | None = None
                 ) -> tuple[MotionResult, list[MotionResult]]:
        """Run phases in order, stopping at the first failure.

        Args:
            plan: the phases.
            on_phase: called after each phase with (phase, result), e.g. to re-observe.

        Returns:
            (the failing result or the last one, results of every phase run).
        """
        results: list[MotionResult] = []
        for phase in plan.phases:
            result = self.run_phase(phase)
            results.append(result)
            if on_phase is not None:
                on_phase(phase, result)
            if not result.ok:
                return result, results
        last = results[-1] if results else MotionResult(True, Reason.SUCCESS)
        return last, results
