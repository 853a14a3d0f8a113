"""Path feasibility over a kinematics model, no simulator: reachability of grasps, IK of the whole
approach, lift and opening motion, the arm's clearance from the table, and the hand's and the
arm's from the observed points of everything else (`Clutter`).

`Kinematics` is what the checks ask of the arm; `ArmModel` is the Panda's, from `PandaIK`
(pytorch-kinematics FK and Jacobians of the URDF) in a base frame. The episode builds one around
its controller (`ArmModel.of_controller`: same IK, same RNG, the live joints as the start);
tests build one from the URDF alone.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import torch

from grasping.actuation import actuation_waypoints
from grasping.arm_hulls import ARM_LINKS, link_hulls, lowest_hull_z
from grasping.control import ControllerConfig, MotionResult, plan_line
from grasping.estimators import ObjectEstimate
from grasping.free_motion import connect, densify
from grasping.gripper import flipped, hand_hits, lowest_hand_z, raised, retreat
from grasping.ik import IKResult, PandaIK
from grasping.obstacles import thin_points
from grasping.plan_types import Candidate, PlanFailure, PlannerConfig
from grasping.robot import HOME_Q, MAX_WIDTH
from grasping.types import Phase, PhaseKind, PhaseRole, Reason
from sim.geometry import invert_transform
from sim.seeding import make_rng

UPPER_ARM = ("panda_link3", "panda_link4", "panda_link5")  # shoulder to wrist: the forearm's centre line
WRIST = ("panda_link5", "panda_link7", "panda_link8")  # wrist to the hand's flange
ARM_LINE = UPPER_ARM + WRIST[1:]  # shoulder to flange: the arm's centre line against obstacles


class Kinematics(Protocol):
    """The arm as the feasibility checks see it. Poses are world-frame (4, 4), joints (7,)."""

    T_world_base: np.ndarray
    home_q: np.ndarray  # (7,) the relaxed posture solutions are ranked against
    lower: np.ndarray  # (7,) joint limits
    upper: np.ndarray

    def current_q(self) -> np.ndarray: ...
    def solve_ik(self, T_world_tcp: np.ndarray, q_seed: np.ndarray | None = None,
                 num_restarts: int | None = None) -> IKResult: ...
    def plan_linear(self, T_world_goal: np.ndarray, q_start: np.ndarray
                    ) -> tuple[np.ndarray | None, MotionResult | None]: ...
    def T_world_tcp_of(self, q: np.ndarray) -> np.ndarray: ...
    def link_positions(self, q: np.ndarray, names: tuple[str, ...]) -> list[np.ndarray]: ...
    def lowest_link_z(self, q: np.ndarray) -> np.ndarray: ...


class ArmModel:
    """The Panda's kinematics without a simulator.

    Args:
        ik: the IK model (its chain gives the link positions too).
        T_world_base: (4, 4) the robot's mounting; default the world origin.
        rng: the source of IK restarts (the episode shares its controller's).
        home_q: (7,) the relaxed posture.
        line: the step sizes of straight lines (the controller's, so its lines are the checked ones).
        q_now: the current joints, or a function returning them; default `home_q`.
    """

    def __init__(self, ik: PandaIK, T_world_base: np.ndarray | None = None, rng: np.random.Generator | None = None,
                 home_q: np.ndarray | tuple[float, ...] = HOME_Q, line: ControllerConfig | None = None,
                 q_now: np.ndarray | Callable[[], np.ndarray] | None = None) -> None:
        self.ik = ik
        self.T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=np.float64)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.home_q = np.asarray(home_q, dtype=np.float64)
        self.line = line if line is not None else ControllerConfig()
        self._q_now = q_now
        self.lower, self.upper = ik.lower, ik.upper
        self._frames_of: tuple[object, dict[str, np.ndarray]] = (None, {})

    @classmethod
    def of_controller(cls, controller) -> ArmModel:
        """The model a `grasping.control.Controller` moves: its IK, RNG, line steps and live joints."""
        robot = controller.robot
        return cls(controller.ik, robot.T_world_base, controller.rng, robot.home_q, controller.config,
                   q_now=robot.joint_positions)

    def current_q(self) -> np.ndarray:
        q = self._q_now() if callable(self._q_now) else self._q_now
        return self.home_q.copy() if q is None else np.asarray(q, dtype=np.float64)

    def solve_ik(self, T_world_tcp: np.ndarray, q_seed: np.ndarray | None = None,
                 num_restarts: int | None = None) -> IKResult:
        """IK for (4, 4) or (N, 4, 4) world targets; the seed defaults to the current joints."""
        T_base_tcp = invert_transform(self.T_world_base) @ np.asarray(T_world_tcp, dtype=np.float64)
        q_seed = self.current_q() if q_seed is None else q_seed
        return self.ik.solve(T_base_tcp, q_seed=q_seed, rng=self.rng, num_restarts=num_restarts)

    def plan_linear(self, T_world_goal: np.ndarray, q_start: np.ndarray
                    ) -> tuple[np.ndarray | None, MotionResult | None]:
        return plan_line(q_start, T_world_goal, self.T_world_tcp_of, self.solve_ik, self.line)

    def T_world_tcp_of(self, q: np.ndarray) -> np.ndarray:
        """(..., 7) -> (..., 4, 4)."""
        return self.T_world_base @ self.ik.fk(q)

    def link_positions(self, q: np.ndarray, names: tuple[str, ...]) -> list[np.ndarray]:
        """(K, 7) joints -> one (K, 3) array of base-frame link origins per name."""
        return [T[:, :3, 3] for T in self._link_frames(q, names)]

    def lowest_link_z(self, q: np.ndarray) -> np.ndarray:
        """(K, 7) joints -> (K,) world z of the lowest point of the arm's links 1 to 7 (their
        collision hulls, `grasping.arm_hulls`)."""
        hulls = link_hulls(self.ik.urdf_path)
        frames = [self.T_world_base @ T for T in self._link_frames(q, ARM_LINKS)]
        return lowest_hull_z(frames, [hulls[n] for n in ARM_LINKS])

    def _link_frames(self, q: np.ndarray, names: tuple[str, ...]) -> list[np.ndarray]:
        """(K, 7) joints -> one (K, 4, 4) base-frame link pose array per name.

        One forward pass gives every link; the last one is kept, since the checks of a path ask
        for several links' frames of the same configurations in turn."""
        q = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 7)
        key = (q.shape, q.tobytes())
        if self._frames_of[0] != key:
            qt = torch.as_tensor(q, dtype=self.ik.dtype)
            with torch.no_grad():
                frames = self.ik.chain.forward_kinematics(qt, end_only=False)
            self._frames_of = (key, {n: T.get_matrix().numpy() for n, T in frames.items()})
        return [self._frames_of[1][n] for n in names]


# Clearance and posture -------------------------------------------------------------------------


def arm_height(kin: Kinematics, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest world z per configuration of a joint path (K, 7): of the upper arm and forearm
    centre line (shoulder to wrist), and of the wrist to the hand, each (K,)."""
    q = np.asarray(path, dtype=np.float64).reshape(-1, 7)
    z0 = float(kin.T_world_base[2, 3])

    def low(names: tuple[str, ...]) -> np.ndarray:
        pts = kin.link_positions(q, names)
        out = np.full(q.shape[0], np.inf)
        for a, b in zip(pts[:-1], pts[1:]):
            for t in np.linspace(0.0, 1.0, 5):
                out = np.minimum(out, ((1 - t) * a + t * b)[:, 2])
        return out + z0

    return low(UPPER_ARM), low(WRIST)


def links_clear(kin: Kinematics, path: np.ndarray, config: PlannerConfig) -> bool:
    """No link's collision hull along the path (K, 7) comes within `link_clearance` of the table
    unless an end of the path does (a pull may end with the wrist housing near the table), nor
    ever within `link_floor` unless the path starts there (the motion away from such an end),
    nor ever into it. The episode holds the segments it runs to this too."""
    links = kin.lowest_link_z(np.ascontiguousarray(path, dtype=np.float64))
    return bool(_links_ok(links, links[0], links[-1], config).all())


def _links_ok(links: np.ndarray, first: float, last: float, config: PlannerConfig) -> np.ndarray:
    """`links_clear`'s rule per configuration: links (K,) lowest hull z, first / last the ends'."""
    floor = min(config.link_floor, max(first - 0.002, 0.0))
    return links >= max(min(config.link_clearance, first, last) - 0.002, floor)


def _heights(kin: Kinematics, path: np.ndarray) -> np.ndarray:
    """(K, 7) -> (K, 4) world z per configuration: the lowest link hull, the forearm's and the
    wrist's centre lines, the open hand."""
    path = np.ascontiguousarray(path, dtype=np.float64).reshape(-1, 7)
    arm, wrist = arm_height(kin, path)
    hand = lowest_hand_z(kin.T_world_tcp_of(path), MAX_WIDTH)
    return np.stack([kin.lowest_link_z(path), arm, wrist, hand], axis=1)


def _heights_ok(h: np.ndarray, first: np.ndarray, last: np.ndarray, config: PlannerConfig,
                wrist_floor: float | None = None) -> np.ndarray:
    """`path_clear`'s rule per configuration: h (K, 4) `_heights`, first / last (4,) the ends'."""
    wrist_limit = (min(config.arm_clearance, first[2], last[2]) if wrist_floor is None else wrist_floor) - 0.005
    # The hand itself (20 cm across its closing axis, which stands vertical at a door's bar)
    # reaches below the wrist line: no lower than the table clearance, or than at the ends.
    hand_limit = min(config.table_clearance, first[3], last[3]) - 0.005
    return (_links_ok(h[:, 0], first[0], last[0], config) & (h[:, 1] >= config.arm_clearance)
            & (h[:, 2] >= wrist_limit) & (h[:, 3] >= hand_limit))


def path_clear(kin: Kinematics, path: np.ndarray, config: PlannerConfig, wrist_floor: float | None = None) -> bool:
    """The path (K, 7) keeps the arm off the table: the forearm (6 cm thick) always `arm_clearance`
    above it; the wrist never lower than at the path's ends, where a low grasp brings it down,
    or than `wrist_floor` when given (an opening motion must not lower it below the grasp's);
    the open hand never below `table_clearance` or its ends; and the links' hulls as
    `links_clear` says."""
    h = _heights(kin, path)
    return bool(_heights_ok(h, h[0], h[-1], config, wrist_floor).all())


def _empty() -> np.ndarray:
    return np.zeros((0, 3))


@dataclass(frozen=True)
class Clutter:
    """Observed points the motions must miss, world frame.

    Attributes:
        others: (M, 3) everything but the target (`Observation.obstacles`): no motion may touch it.
        target: (N, 3) the target's own points: the free motions up to the pre-grasp must miss
            them too (the approach, the lift and the opening motion close on it by design).
    """

    others: np.ndarray = field(default_factory=_empty)
    target: np.ndarray = field(default_factory=_empty)


def segment_distances(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each point to each segment: a, b (..., 3) segment ends, points (N, 3) ->
    (..., N)."""
    ab = b - a
    ap = points - a[..., None, :]
    t = np.clip(np.einsum("...nj,...j->...n", ap, ab) / np.maximum(np.sum(ab * ab, -1), 1e-12)[..., None], 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab[..., None, :], axis=-1)


def arm_hits(kin: Kinematics, path: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Points within `radius` of the arm's centre line (shoulder to flange) per configuration of
    a joint path (K, 7): (K,) int64."""
    q = np.asarray(path, dtype=np.float64).reshape(-1, 7)
    if len(points) == 0:
        return np.zeros(len(q), dtype=np.int64)
    R, t = kin.T_world_base[:3, :3], kin.T_world_base[:3, 3]
    links = np.stack([p @ R.T + t for p in kin.link_positions(q, ARM_LINE)], axis=1)  # (K, L, 3) world
    d = segment_distances(links[:, :-1], links[:, 1:], np.asarray(points, dtype=np.float64))  # (K, L-1, N)
    return np.sum(d.min(axis=1) < radius, axis=-1)


def clutter_hits(kin: Kinematics, path: np.ndarray, width: float, clutter: Clutter, config: PlannerConfig,
                 free: bool) -> int:
    """The most observed points the open hand and the arm hold at any configuration of a joint
    path (K, 7): of the others (the hand grown by `obstacle_margin`, its closing region included)
    and, for a free motion (`free`), of the target's as well (the hand as it is)."""
    return int(clutter_counts(kin, path, width, clutter, config, free).max(initial=0))


def clutter_counts(kin: Kinematics, path: np.ndarray, width: float, clutter: Clutter, config: PlannerConfig,
                   free: bool) -> np.ndarray:
    """`clutter_hits` per configuration of a joint path (K, 7): (K,) int64."""
    q = np.asarray(path, dtype=np.float64).reshape(-1, 7)
    if len(clutter.others) == 0 and not (free and len(clutter.target)):
        return np.zeros(len(q), dtype=np.int64)
    T = kin.T_world_tcp_of(q)
    hits = hand_hits(T, width, clutter.others, margin=config.obstacle_margin, between=True)
    arm_points = clutter.others
    if free and len(clutter.target):
        hits = hits + hand_hits(T, width, clutter.target)
        arm_points = np.concatenate([clutter.others, clutter.target])
    return hits + arm_hits(kin, q, arm_points, config.arm_radius)


def _hits_clutter(kin: Kinematics, path: np.ndarray, width: float, clutter: Clutter, config: PlannerConfig,
                  free: bool, what: str) -> PlanFailure | None:
    n = clutter_hits(kin, path, width, clutter, config, free)
    if n > config.obstacle_tolerance:
        return PlanFailure(Reason.COLLISION, f"{what} would hit an observed object ({n} points in the way)")
    return None


def posture_cost(kin: Kinematics, q: np.ndarray) -> np.ndarray:
    """(..., 7) -> (...): low for relaxed configurations, steep near joint limits.

    The IK returns whichever branch converged; a wrist or elbow at its limit reaches the grasp
    but cannot follow a line or an arc from it, so solutions are ranked by posture.
    """
    mid, half = (kin.upper + kin.lower) / 2, (kin.upper - kin.lower) / 2
    u = (np.asarray(q) - mid) / half
    return np.sum(u**8, axis=-1) + 0.3 * np.sum((np.asarray(q) - kin.home_q) ** 2, axis=-1)


# Reachability -----------------------------------------------------------------------------------


def reachable_grasps(kin: Kinematics, candidates: list[Candidate], config: PlannerConfig
                     ) -> list[tuple[float, int, int, np.ndarray]] | PlanFailure:
    """IK of every grasp and its twin (turned by pi about the approach) in one batch, from the
    relaxed home posture plus `ik_restarts` random restarts; the two best-postured distinct
    branches of each. Returns (ranking score, candidate index, twin 0 | 1, (7,) joints), unsorted.
    """
    poses = []
    for c in candidates:
        poses += [c.T_world_tcp, flipped(c.T_world_tcp)]
    res = kin.solve_ik(np.stack(poses), q_seed=kin.home_q, num_restarts=config.ik_restarts)
    options = []
    for i, c in enumerate(candidates):
        for twin in (0, 1):
            k = 2 * i + twin
            qs = res.all_q[k][res.all_success[k]]
            if len(qs) == 0:
                continue
            cost = posture_cost(kin, qs)
            kept: list[np.ndarray] = []
            for m in np.argsort(cost):
                if all(np.abs(qs[m] - q).max() > 0.3 for q in kept):
                    kept.append(qs[m])
                    options.append((c.score - 0.05 * float(cost[m]), i, twin, qs[m]))
                if len(kept) == 2:
                    break
    if not options:
        best = int(np.argmin(res.pos_err))
        return PlanFailure(Reason.NO_GRASP, f"none of {len(candidates)} candidates is reachable "
                                            f"(best {res.pos_err[best] * 1000:.0f} mm off)")
    return options


# Paths ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reach:
    """The checked way into a grasp: phases from opening the hand to the end of the approach,
    q_first (7,) the free motion's goal, q_at (7,) the joints at the grasp, q_way (K, 7) the
    free motion's waypoints between the arm's joints and q_first (none for a joint-space line)."""

    phases: tuple[Phase, ...]
    q_first: np.ndarray
    q_at: np.ndarray
    q_way: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))


def _route_above(kin: Kinematics, q_now: np.ndarray, T_goal: np.ndarray, q_goal: np.ndarray, config: PlannerConfig,
                 blocked: Callable[[np.ndarray, bool, str], PlanFailure | None], clutter: Clutter, width: float
                 ) -> tuple[list[Phase], np.ndarray, np.ndarray, np.ndarray] | PlanFailure:
    """A free motion to `T_goal` (4, 4) that goes round above: to the pose `via_height` above the
    goal, then straight down to it. The way to that pose, the first that is clear:
    1. a joint-space line from where the arm is;
    2. straight up from where the hand is to the via's height first;
    3. a joint-space search round what the line would hit (`grasping.free_motion`): a hand in
       front of a door it has just let go, the door's top edge between it and a goal beyond, the
       wrist near a limit so that no straight Cartesian line leaves the place.

    Returns the phases up to the descent (which the caller names), the waypoints (K, 7) between
    the arm's joints and the move's goal (K = 0 but for the search), the move's goal joints (7,)
    and the joints at the goal (7,); or why no way is clear."""
    cfg = config
    T_via = raised(T_goal, cfg.via_height)
    rv = kin.solve_ik(T_via, q_seed=q_goal, num_restarts=0)
    if not rv.success[0]:
        return PlanFailure(Reason.COLLISION, "the free motion to it would hit the table")
    q_via = rv.q[0]
    descent, failure = kin.plan_linear(T_goal, q_start=q_via)
    if failure is not None or not path_clear(kin, descent, cfg):
        return PlanFailure(Reason.IK_FAILURE, "no straight descent from above")
    descent_hit = blocked(descent, True, "the descent to it")
    if descent_hit is not None:
        return descent_hit
    via = Phase("via", PhaseKind.MOVE, T_world_tcp=T_via)
    T_now = kin.T_world_tcp_of(q_now)
    rise = max(cfg.via_height, float(T_via[2, 3] - T_now[2, 3]))
    first: PlanFailure | None = None
    for up in dict.fromkeys((0.0, rise, cfg.via_height)):  # the move from where the hand is, then after a rise
        phases, q_move = [], q_now
        if up > 0.0:
            T_up = raised(T_now, up)
            line, failure = kin.plan_linear(T_up, q_start=q_now)
            if failure is not None or not path_clear(kin, np.concatenate([[q_now], line]), cfg):
                continue
            if blocked(line, True, "the rise above it") is not None:
                continue
            phases, q_move = [Phase("rise", PhaseKind.LINEAR, T_world_tcp=T_up)], line[-1]
        move = np.linspace(q_move, q_via, 20)
        failure = (None if path_clear(kin, move, cfg) else
                   PlanFailure(Reason.COLLISION, "the free motion to it would hit the table"))
        failure = failure or blocked(move, True, "the free motion above it")
        if failure is None:
            return phases + [via], np.zeros((0, 7)), q_via, descent[-1]
        first = first or failure
    waypoints = _search_round(kin, q_now, q_via, cfg, clutter, width)
    if waypoints is not None:
        dense = densify(waypoints, cfg.free_motion.resolution)
        if path_clear(kin, dense, cfg) and blocked(dense, True, "the searched motion above it") is None:
            return [via], waypoints[1:-1], q_via, descent[-1]
    assert first is not None
    return first


def search_obstacles(clutter: Clutter, config: PlannerConfig) -> Clutter:
    """What a free-motion search must keep clear of: every observed point, the target's counted
    as the others' are (the hand grown, its closing region included), thinned to one per
    `search_voxel` cube. A search wanders where no straight line goes, and a hand that starts
    with a door's edge between its open fingers drags the door with it."""
    return Clutter(thin_points(np.concatenate([clutter.others, clutter.target]), config.search_voxel))


def _search_round(kin: Kinematics, q_start: np.ndarray, q_goal: np.ndarray, config: PlannerConfig,
                  clutter: Clutter, width: float) -> np.ndarray | None:
    """RRT-Connect from q_start to q_goal (7,) over the configurations clear of the table (as
    `path_clear` holds a path between those two ends) and of all the observed points, the
    target's held to the others' rule: thinned to one per `search_voxel` cube, of which no more
    may be in the way than at either end, and never more than `obstacle_tolerance` (the caller
    checks the path found against all of them).
    Returns (K, 7) waypoints, the ends included, or None."""
    points = search_obstacles(clutter, config)
    ends = np.stack([q_start, q_goal])
    heights = _heights(kin, ends)
    allowed = min(int(clutter_counts(kin, ends, width, points, config, True).max()), config.obstacle_tolerance)

    def valid(qs: np.ndarray) -> np.ndarray:
        ok = _heights_ok(_heights(kin, qs), heights[0], heights[1], config)
        ok[ok] = clutter_counts(kin, qs[ok], width, points, config, True) <= allowed
        return ok

    # Samples from the ends alone: the search replays from its inputs, and leaves the IK's
    # random stream (and so every later plan) as it would be without it.
    rng = make_rng("free_motion", q_start.tobytes(), q_goal.tobytes())
    return connect(q_start, q_goal, valid, kin.lower, kin.upper, rng, config.free_motion)


def check_reach(kin: Kinematics, c: Candidate, q_grasp: np.ndarray, config: PlannerConfig,
                staged: bool, clutter: Clutter = Clutter()) -> Reach | PlanFailure:
    """Free motion (via a pose above if the arm would sweep the table) to the pre-grasp (from a
    staging pose `staging_distance` further back if `staged`), then the straight approach; every
    motion clear of the clutter (the target's points too, up to the pre-grasp)."""
    cfg = config

    def blocked(path: np.ndarray, free: bool, what: str) -> PlanFailure | None:
        return _hits_clutter(kin, path, c.width, clutter, cfg, free, f"{c.label}: {what}")

    T_pre = retreat(c.T_world_tcp, cfg.pregrasp_distance)
    T_first = retreat(T_pre, cfg.staging_distance) if staged else T_pre
    # An approach from below (a low handle) puts the pre-grasp and staging poses lower still.
    if lowest_hand_z(np.stack([T_pre, T_first]), c.width).min() < cfg.table_clearance:
        return PlanFailure(Reason.COLLISION, f"{c.label}: the hand would be in the table before the approach")
    res = kin.solve_ik(T_first, q_seed=q_grasp, num_restarts=0)
    if not res.success[0]:
        return PlanFailure(Reason.IK_FAILURE, f"{c.label}: {'staging' if staged else 'pre-grasp'} pose not reachable")
    q = res.q[0]
    q_first = q.copy()
    q_way = np.zeros((0, 7))
    q_now = kin.current_q()
    phases = [Phase("open", PhaseKind.OPEN, width=c.width)]
    first, role = ("staging", PhaseRole.MOTION) if staged else ("pregrasp", PhaseRole.PREGRASP)
    direct = np.linspace(q_now, q, 20)
    on_table = not path_clear(kin, direct, cfg)
    hit = None if on_table else blocked(direct, True, "the free motion to it")
    if not on_table and hit is None:
        phases.append(Phase(first, PhaseKind.MOVE, T_world_tcp=T_first, role=role))
    else:  # the free motion would sweep the arm through the table or an object: go via a pose above
        route = _route_above(kin, q_now, T_first, q, cfg, blocked, clutter, c.width)
        if isinstance(route, PlanFailure):
            return hit or route
        above, q_way, q_first, q = route
        phases += above + [Phase(first, PhaseKind.LINEAR, T_world_tcp=T_first, role=role)]
    if staged:
        path, failure = kin.plan_linear(T_pre, q_start=q)
        if failure is not None:
            return PlanFailure(failure.reason, f"{c.label} to the pre-grasp: {failure.detail}")
        if not path_clear(kin, np.concatenate([[q], path]), cfg):
            return PlanFailure(Reason.COLLISION, f"{c.label}: the arm would touch the table on the way to the pre-grasp")
        hit = blocked(path, True, "the way to the pre-grasp")
        if hit is not None:
            return hit
        q = path[-1]
        phases.append(Phase("pregrasp", PhaseKind.LINEAR, T_world_tcp=T_pre, role=PhaseRole.PREGRASP))
    path, failure = kin.plan_linear(c.T_world_tcp, q_start=q)
    if failure is not None:
        return PlanFailure(failure.reason, f"{c.label} approach: {failure.detail}")
    if not path_clear(kin, np.concatenate([[q_first], path]), cfg):
        return PlanFailure(Reason.COLLISION, f"{c.label}: the arm would touch the table on the approach")
    hit = blocked(path, False, "the approach")
    if hit is not None:
        return hit
    phases.append(Phase("approach", PhaseKind.LINEAR, T_world_tcp=c.T_world_tcp, role=PhaseRole.APPROACH))
    return Reach(tuple(phases), q_first, path[-1], q_way)


def check_lift(kin: Kinematics, c: Candidate, q_at: np.ndarray, config: PlannerConfig,
               clutter: Clutter = Clutter()) -> np.ndarray | PlanFailure:
    """The (4, 4) pose `lift_height` (or the candidate's higher `lift`) straight above the grasp,
    if a straight line clear of the clutter gets there."""
    T_lift = raised(c.T_world_tcp, max(config.lift_height, c.lift))
    path, failure = kin.plan_linear(T_lift, q_start=q_at)
    if failure is not None:
        return PlanFailure(failure.reason, f"{c.label} lift: {failure.detail}")
    hit = _hits_clutter(kin, path, c.width, clutter, config, False, f"{c.label}: the lift")
    return T_lift if hit is None else hit


TABLE_TOUCH = "the arm would touch the table"  # how a table-test failure of a motion reads


def check_arc(kin: Kinematics, c: Candidate, q_at: np.ndarray, estimate: ObjectEstimate, joint: int,
              target: float, enough: float, follows: tuple[float, ...], config: PlannerConfig,
              clutter: Clutter = Clutter()) -> tuple[float | PlanFailure, float, bool]:
    """The joint state to drive to, the hand's follow fraction and whether the arc falls short
    of the goal (a regrasp must finish it), from IK along the whole opening motion.

    Each follow fraction is tried in order towards `target`; an arc that stops being followable
    is accepted up to its last reachable waypoint when that still reaches `enough`, and the
    longest such arc wins. Failing that, an arc that gets at least `min_regrasp_progress` of the
    way is returned as partial.
    """
    cfg = config
    revolute = estimate.joint_type[joint] == "revolute"
    step = cfg.arc_step if revolute else cfg.line_step
    state = float(estimate.joint_state[joint])
    best: tuple[float, float] | None = None
    longest: tuple[float, float] = (state, 1.0)
    first_failure: PlanFailure | None = None
    wrist_floor = min(cfg.actuation_wrist_clearance, float(arm_height(kin, q_at[None])[1][0]))
    for follow in follows:
        goal = target
        if (1.0 - follow) * (target - state) > cfg.max_relative_turn + 1e-9:
            goal = state + cfg.max_relative_turn / (1.0 - follow)
        waypoints = actuation_waypoints(c.T_world_tcp, estimate, joint, goal, step, follow)
        reached, q = state, q_at

        def segment(T: np.ndarray, k: int) -> tuple[np.ndarray | None, PlanFailure | None, bool]:
            """The joint path to T from q, or why not, and whether the table is why."""
            path, fail = kin.plan_linear(T, q_start=q)
            if fail is not None:
                return None, PlanFailure(fail.reason, f"{c.label} actuation segment {k}: {fail.detail}"), False
            if not path_clear(kin, path, cfg, wrist_floor):
                return None, PlanFailure(Reason.COLLISION, f"{c.label} actuation segment {k}: {TABLE_TOUCH}"), True
            return path, _hits_clutter(kin, path, c.width, clutter, cfg, False, f"{c.label} actuation segment {k}"), False

        failure: PlanFailure | None = None
        for k, (T, s_k) in enumerate(waypoints):
            path, failure, table = segment(T, k)
            if failure is not None:
                if not table:
                    break
                # Where the table stops a segment, the arc goes on in `arc_refine` times finer
                # steps up to the first that the table stops too: the pull ends near where the
                # arm must stop, not up to a whole segment before it. (Not at a joint jump or
                # the edge of reach, which are no place to go closer to.)
                for T_fine, s_fine in actuation_waypoints(c.T_world_tcp, estimate, joint, s_k, step / cfg.arc_refine, follow):
                    if s_fine <= reached + 1e-9 or s_fine >= s_k - 1e-9:
                        continue
                    path, fine_failure, _ = segment(T_fine, k)
                    if fine_failure is not None:
                        break
                    q, reached = path[-1], s_fine
                break
            q, reached = path[-1], s_k
        if failure is None and reached >= enough:
            return reached, follow, False
        first_failure = first_failure or failure
        if reached >= enough and (best is None or reached > best[0]):
            best = (reached, follow)
        if reached > longest[0]:
            longest = (reached, follow)
    if best is not None:
        return best[0], best[1], False
    if longest[0] - state >= (cfg.min_regrasp_progress_revolute if revolute else cfg.min_regrasp_progress_prismatic):
        return longest[0], longest[1], True
    if first_failure is None:
        first_failure = PlanFailure(Reason.NO_GRASP, f"{c.label}: the joint cannot turn enough before its limit")
    return first_failure, 1.0, False


__all__ = ["Kinematics", "ArmModel", "Clutter", "segment_distances", "arm_hits", "clutter_hits", "search_obstacles", "arm_height", "links_clear", "path_clear", "TABLE_TOUCH", "posture_cost", "reachable_grasps", "Reach",
           "check_reach", "check_lift", "check_arc"]
