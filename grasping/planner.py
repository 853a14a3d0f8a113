"""Grasp planning from a pose estimate: category rules on the estimated part boxes, checked and scored.

The planner is a callable `(observation, estimate) -> Plan | PlanFailure`. It never reads the
simulator: everything comes from the estimate (part poses, box sizes, joints, world frame) and the
observed points (clearance of the fingers, handle location on a part's front).

Per category (part frames: canonical axes, origin at the part's box centre; z up, +x front):
- can: top-down around the top of the body, any yaw; side grasps around the middle.
- bottle: side grasps around the lower body; top-down on the cap.
- box: top-down across the narrow horizontal side.
- bowl: top-down pinch of the rim wall, one finger inside, fingers closing radially.
- mug: the same rim pinch on the body (the box less the handle's reach at +x), away from the handle.
- scissors: top-down across the lower (root) blade, where the observed points of that part lie,
  fingers clear of every other observed point.
- eyeglasses: top-down across the bridge of the front frame (the root part), clear of the temples.
- drawer, dishwasher: horizontal grasp of the handle (points standing out of the part's front),
  fingers closing vertically; laptop: pinch of the lid's front edge.
Open tasks then follow the estimated joint: an arc about the hinge axis or a line along the slide.

TCP frame (grasping.robot): z = approach, y = closing direction; pads at the TCP, fingertips
`FINGER_TIP` beyond it along z.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasping.control import Controller
from grasping.estimators import ObjectEstimate
from grasping.observation import Observation
from grasping.robot import MAX_WIDTH
from grasping.types import Grasp, Phase, PhaseKind, Plan, Reason
from sim.categories import get_category
from sim.geometry import axis_angle_to_matrix, invert_transform, make_transform, transform_points

# Finger and hand geometry in the TCP frame (pybullet_data's panda collision meshes).
FINGER_TIP = 0.0088  # fingertips beyond the TCP along the approach axis
FINGER_HALF_X = 0.0105  # half the finger's width (TCP x)
FINGER_THICKNESS = 0.022  # outward from the pad face (TCP y)
FINGER_BACK = 0.045  # finger length behind the TCP, to the hand
HAND_HALF = (0.032, 0.104)  # the hand's half sizes along TCP x and y
HAND_FRONT = 0.037  # the hand's face lies this far behind the TCP

UP = np.array([0.0, 0.0, 1.0])
FLAT_LABELS = ("blade",)
PUSH_LABELS = ("lift",)  # the part is pushed by the closed fingers, not grasped
STAGED = ("drawer", "dishwasher")  # tall fronts: reach the pre-grasp by a straight line from further back
# Open tasks whose grasp may turn relative to the part about an axis parallel to the hinge.
SLIDING_GRASP = ("dishwasher", "laptop")


@dataclass(frozen=True)
class PlannerConfig:
    """Distances in metres, angles in radians."""

    pregrasp_distance: float = 0.10  # retreat along the approach axis before the straight approach
    lift_height: float = 0.22  # straight up after closing (pick); success needs 0.10, a tilting bowl sags
    hold_time: float = 2.0  # seconds held after the lift (pick success window)
    table_clearance: float = 0.003  # fingertips stay this far above the table at the grasp
    # Flat objects (scissors: 2 to 3 mm blades) are pinched with the fingertips just off the table.
    flat_clearance: float = 0.0012
    min_side_height: float = 0.045  # side grasps: TCP height so the hand clears the table
    max_width: float = MAX_WIDTH - 0.004
    ik_restarts: int = 8  # random IK restarts per candidate when screening reachability
    max_checked: int = 20  # candidates whose full paths are checked before giving up
    # Open tasks: the joint is driven to state + max(open_fraction * remaining, min_open) + margin.
    open_fraction: float = 0.5
    min_open_revolute: float = np.radians(30.0)
    min_open_prismatic: float = 0.10
    open_margin_revolute: float = 0.15
    open_margin_prismatic: float = 0.03
    # An arc that leaves the arm's reach before the target is cut short where it still passes
    # the success threshold by this much (the opening only has to be sufficient, not full).
    min_margin_revolute: float = 0.06
    min_margin_prismatic: float = 0.015
    # Fractions of a hinge's rotation the hand follows along the arc, tried in order. Below 1 the
    # grasped bar (dishwasher handle, parallel to the hinge) turns between the pads, or the pushing
    # fingers (laptop) tilt under the lid: a bottom-hinged door turned rigidly with the hand would
    # bring the wrist under the handle and into the table.
    hand_follow: tuple[float, ...] = (1.0, 0.6, 0.35)
    # Largest turn (rad) of the hand relative to the grasped part along the arc: the fingers
    # must stay clear of the door face behind the bar.
    max_relative_turn: float = 0.45
    # Regrasp: where no arc reaches the goal, one that opens at least this much is executed, then
    # the hand lets go and a new grasp of the part, where it now is, continues the opening.
    min_regrasp_progress_revolute: float = 0.2
    min_regrasp_progress_prismatic: float = 0.04
    # The wrist (forearm end to hand) stays this high along an opening motion.
    actuation_wrist_clearance: float = 0.05
    arc_step: float = np.radians(8.0)  # per actuation segment (re-estimated between segments)
    line_step: float = 0.03
    retreat_distance: float = 0.08
    # Open tasks: a free motion goes to this much further back, then a straight line to the
    # pre-grasp, so the arm never swings into the cabinet on its way.
    staging_distance: float = 0.10
    # Arm links (elbow, forearm, wrist) stay this far above the table along every checked path;
    # a free motion that would dip lower goes through a pose `via_height` above its goal.
    arm_clearance: float = 0.07
    via_height: float = 0.15
    # Laptop: 2 mm steps the fingers may go lower than the observed lid says, to clear its points.
    lid_drop_steps: int = 3


@dataclass(frozen=True)
class Candidate:
    """A scored grasp and the rule that made it."""

    T_world_tcp: np.ndarray
    width: float
    score: float
    label: str
    part: int = 0


@dataclass(frozen=True)
class PlanFailure:
    reason: Reason
    detail: str


@dataclass(frozen=True)
class GraspPlan:
    """A plan plus what the episode loop needs to run and correct it.

    Attributes:
        plan: the phases up to and including close (pick: then lift and hold).
        candidate: the chosen grasp.
        q_grasp: (7,) joints at the grasp. T_part_tcp: (4, 4) the grasp in the frame of the part
            it holds (from the estimate), to tell whether a new estimate moved the target.
        target_state: open tasks: the joint state to reach. joint: the joint to drive.
    """

    plan: Plan
    candidate: Candidate
    q_grasp: np.ndarray
    T_part_tcp: np.ndarray
    joint: int | None = None
    target_state: float | None = None
    q_first: np.ndarray | None = None  # (7,) joints of the free motion's goal, as checked
    table_contact: bool = False  # the fingertips may brush the table (flat objects)
    push: bool = False  # the fingers push the part (closed), rather than grasp it
    follow: float = 1.0  # fraction of the hinge's rotation the hand follows (see PlannerConfig)
    partial: bool = False  # the motion stops short of the goal: a regrasp continues it


def tcp_pose(position: np.ndarray, approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """(4, 4) TCP pose at `position` with z along `approach` and y along `closing` (orthogonalised)."""
    z = np.asarray(approach, dtype=np.float64)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=np.float64)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    return make_transform(np.stack([np.cross(y, z), y, z], axis=-1), np.asarray(position, dtype=np.float64))


def retreat(T: np.ndarray, distance: float) -> np.ndarray:
    """The pose moved back by `distance` along its approach (z) axis."""
    out = T.copy()
    out[:3, 3] -= distance * T[:3, 2]
    return out


def raised(T: np.ndarray, dz: float) -> np.ndarray:
    out = T.copy()
    out[2, 3] += dz
    return out


def flipped(T: np.ndarray) -> np.ndarray:
    out = T.copy()
    out[:3, :2] = -out[:3, :2]
    return out


def horizontal(v: np.ndarray) -> np.ndarray:
    v = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


# Clearance ------------------------------------------------------------------------------------


def finger_collisions(T_world_tcp: np.ndarray, width: float, points_world: np.ndarray, sweep: float) -> int:
    """Observed points inside either open finger, swept back `sweep` along the approach axis."""
    if len(points_world) == 0:
        return 0
    p = transform_points(invert_transform(T_world_tcp), points_world)
    in_x = np.abs(p[:, 0]) < FINGER_HALF_X
    in_z = (p[:, 2] < FINGER_TIP) & (p[:, 2] > -FINGER_BACK - sweep)
    in_y = (np.abs(p[:, 1]) > width / 2) & (np.abs(p[:, 1]) < width / 2 + FINGER_THICKNESS)
    hand = ((np.abs(p[:, 0]) < HAND_HALF[0]) & (np.abs(p[:, 1]) < HAND_HALF[1])
            & (p[:, 2] < -HAND_FRONT) & (p[:, 2] > -HAND_FRONT - 0.09 - sweep))
    return int(np.sum((in_x & in_y & in_z) | hand))


def points_between(T_world_tcp: np.ndarray, width: float, points_world: np.ndarray) -> int:
    """Observed points in the closing region between the pads."""
    if len(points_world) == 0:
        return 0
    p = transform_points(invert_transform(T_world_tcp), points_world)
    return int(np.sum((np.abs(p[:, 0]) < FINGER_HALF_X) & (np.abs(p[:, 1]) < width / 2)
                      & (p[:, 2] < FINGER_TIP) & (p[:, 2] > -0.0095)))


def _hand_corners(width: float, back: bool) -> np.ndarray:
    """(M, 3) TCP-frame corners of the open fingers and the hand's face (and its back if `back`)."""
    xs = (-FINGER_HALF_X, FINGER_HALF_X)
    ys = (-width / 2 - FINGER_THICKNESS, width / 2 + FINGER_THICKNESS)
    corners = [[x, y, z] for x in xs for y in ys for z in (-FINGER_BACK, FINGER_TIP)]
    faces = (-HAND_FRONT, -HAND_FRONT - 0.09) if back else (-HAND_FRONT,)
    corners += [[x, y, z] for x in (-HAND_HALF[0], HAND_HALF[0]) for y in (-HAND_HALF[1], HAND_HALF[1]) for z in faces]
    return np.asarray(corners)


def _lowest_z(T_world_tcp: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(..., 4, 4) poses, (M, 3) TCP-frame corners -> (...) world z of the lowest corner."""
    return (T_world_tcp[..., 2:3, :3] @ corners.T + T_world_tcp[..., 2:3, 3:]).min(axis=(-2, -1))


def lowest_finger_z(T_world_tcp: np.ndarray, width: float) -> float:
    """World z of the lowest corner of the open fingers and the hand's face."""
    return float(_lowest_z(np.asarray(T_world_tcp), _hand_corners(width, back=False)))


def lowest_hand_z(T_world_tcp: np.ndarray, width: float) -> np.ndarray:
    """(..., 4, 4) -> (...) world z of the lowest point of the open fingers and the whole hand
    (its face and back)."""
    return _lowest_z(np.asarray(T_world_tcp), _hand_corners(width, back=True))


def part_points(estimate: ObjectEstimate, points_world: np.ndarray, margin: float = 0.01) -> np.ndarray:
    """(N,) index of the part whose (grown) box each point lies in, nearest box centre on ties; -1 none."""
    N, P = len(points_world), estimate.num_parts
    if N == 0:
        return np.zeros(0, dtype=np.int64)
    excess = np.empty((N, P))
    for p in range(P):
        local = transform_points(invert_transform(estimate.T_world_part[p]), points_world)
        excess[:, p] = (np.abs(local) - estimate.extents[p] / 2).max(axis=1)
    best = np.argmin(excess, axis=1)
    return np.where(excess[np.arange(N), best] <= margin, best, -1)


# Candidate rules ------------------------------------------------------------------------------


class GraspPlanner:
    """Plans a grasp (and the lift or the joint motion) for one category.

    Args:
        category: the object category (its task and rules).
        controller: gives the robot's IK, base pose and current joints (reachability checks).
        config: distances and limits.
    """

    def __init__(self, category: str, controller: Controller, config: PlannerConfig | None = None):
        self.spec = get_category(category)
        self.category = category
        self.controller = controller
        self.config = config if config is not None else PlannerConfig()

    # Public ---------------------------------------------------------------------------------

    def __call__(self, observation: Observation, estimate: ObjectEstimate, joint: int | None = None,
                 exclude: tuple[str, ...] = (), start_state: float | None = None) -> GraspPlan | PlanFailure:
        """A checked plan for the object as estimated, or why there is none.

        Args:
            observation: gives the points for clearance checks and handle location.
            estimate: the object's estimate in the world frame.
            joint: open tasks: which joint to open (default: the first).
            exclude: labels of candidates that already failed in this episode.
            start_state: open tasks: the joint's state when the episode began (a regrasp continues
                an opening: the goal still counts from there).
        """
        points = observation.points_world()
        if self.spec.task == "open":
            joint = 0 if joint is None else int(joint)
            if len(estimate.joint_type) <= joint:
                return PlanFailure(Reason.ESTIMATOR_ERROR, f"estimate has {len(estimate.joint_type)} joints; "
                                                           f"the task needs joint {joint}")
        candidates = self.candidates(estimate, points, joint)
        candidates = [c for c in candidates if c.label not in exclude]
        if not candidates:
            return PlanFailure(Reason.NO_GRASP, f"no {self.category} grasp candidate passes the clearance checks")
        return self._choose(candidates, estimate, joint, start_state)

    def candidates(self, estimate: ObjectEstimate, points: np.ndarray, joint: int | None = None) -> list[Candidate]:
        """Every rule's candidates for this estimate, filtered by table and finger clearance, best first."""
        rule = getattr(self, f"_rule_{self.category}", None)
        if rule is None:
            return []
        raw: list[Candidate] = rule(estimate, points, joint) if self.spec.task == "open" else rule(estimate, points)
        out = []
        for c in raw:
            if c.width > self.config.max_width + 1e-9:
                continue
            clearance = self.config.flat_clearance if c.label.startswith(FLAT_LABELS) else self.config.table_clearance
            if lowest_finger_z(c.T_world_tcp, c.width) < clearance - 1e-6:
                continue
            if finger_collisions(c.T_world_tcp, c.width, points, self.config.pregrasp_distance) > 2:
                continue
            out.append(c)
        return sorted(out, key=lambda c: -c.score)

    # Category rules (world frame) -------------------------------------------------------------

    def _root(self, estimate: ObjectEstimate, p: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = estimate.T_world_part[p]
        return T[:3, :3], T[:3, 3], estimate.extents[p]

    def _base_xy(self) -> np.ndarray:
        return self.controller.robot.T_world_base[:3, 3]

    def _top_down_ring(self, center: np.ndarray, z: float, width: float, label: str, score: float,
                       n: int = 12) -> list[Candidate]:
        out = []
        for k in range(n):  # a parallel gripper repeats after pi
            a = np.pi * k / n
            T = tcp_pose(np.array([center[0], center[1], z]), -UP, [np.cos(a), np.sin(a), 0.0])
            out.append(Candidate(T, width, score, f"{label}{k}"))
        return out

    def _side(self, center: np.ndarray, z: float, width: float, label: str, score: float) -> list[Candidate]:
        """Approaches from the robot's side, fanned out by up to 50 degrees and pitched down.

        The closing axis stays horizontal, so the pads still meet an upright body along vertical
        lines; the pitch is what the arm needs: its wrist cannot point level this low and this near.
        """
        toward = horizontal(center - self._base_xy())
        out = []
        k = 0
        for pitch in (35.0, 50.0, 15.0):
            for deg in (0, -25, 25, -50, 50):
                d = axis_angle_to_matrix(UP, np.radians(deg)) @ toward
                closing = np.cross(UP, d)
                approach = axis_angle_to_matrix(closing, np.radians(pitch)) @ d
                T = tcp_pose(np.array([center[0], center[1], z]), approach, closing)
                out.append(Candidate(T, width, score - 0.002 * abs(deg) - 0.001 * abs(pitch - 35), f"{label}{k}"))
                k += 1
        return out

    def _observed_top(self, estimate: ObjectEstimate, points: np.ndarray) -> float:
        """World z of the object's top: the observed cloud's (its 99th percentile), which the
        camera above sees directly, else the estimated box's. The estimated height of a tall box
        can be 4 cm short, which would close the fingers inside it."""
        R, c, e = self._root(estimate)
        estimated = float(c[2] + np.abs(R[2]) @ e / 2)
        if len(points) < 20:
            return estimated
        return float(np.percentile(points[:, 2], 99))

    def _upright(self, R: np.ndarray) -> bool:
        return R[2, 2] > np.cos(np.radians(35))

    def _cylinder(self, estimate: ObjectEstimate) -> tuple[np.ndarray, float, float, float]:
        """Axis point at the bottom, diameter, height, bottom z of an upright solid of revolution."""
        R, c, e = self._root(estimate)
        diameter = float(max(e[0], e[1]))
        bottom = c - R[:, 2] * e[2] / 2
        return bottom, diameter, float(e[2]), float(bottom[2])

    def _rule_can(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        if not self._upright(R):
            return self._lying_cylinder(estimate)
        bottom, dia, h, _ = self._cylinder(estimate)
        top = self._observed_top(estimate, points)
        width = min(self.config.max_width, dia + 0.02)
        out = self._top_down_ring(c, max(top - 0.016, 0.012), width, "top", 1.0)
        out += self._side(c, float(np.clip(bottom[2] + 0.5 * h, self.config.min_side_height, top - 0.015)),
                          width, "side", 0.8)
        return out

    def _rule_bottle(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        if not self._upright(R):
            return self._lying_cylinder(estimate)
        bottom, dia, h, _ = self._cylinder(estimate)
        width = min(self.config.max_width, dia + 0.02)
        out = self._side(c, float(np.clip(bottom[2] + 0.3 * h, self.config.min_side_height, bottom[2] + 0.5 * h)),
                         width, "side", 1.0)
        out += self._top_down_ring(c, self._observed_top(estimate, points) - 0.011, 0.06, "cap", 0.7)
        return out

    def _lying_cylinder(self, estimate: ObjectEstimate) -> list[Candidate]:
        """A can or bottle on its side: top-down across the body, fingers perpendicular to its axis."""
        R, c, e = self._root(estimate)
        axis = horizontal(R[:, 2])
        dia = float(max(e[0], e[1]))
        closing = np.cross(UP, axis)
        out = []
        for k, s in enumerate((0.0, -0.2, 0.2)):
            pos = c + axis * s * e[2]
            pos[2] = max(pos[2] + 0.3 * dia - 0.01, 0.013)
            out.append(Candidate(tcp_pose(pos, -UP, closing), min(self.config.max_width, dia + 0.02), 0.6 - abs(s),
                                 f"lying{k}"))
        return out

    def _rule_box(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        # The box's vertical axis is the one most aligned with world z; grasp across the narrower other.
        up = int(np.argmax(np.abs(R[2])))
        others = [a for a in range(3) if a != up]
        narrow, long = sorted(others, key=lambda a: e[a])
        top = self._observed_top(estimate, points)
        z = max(top - 0.02, 0.013)
        width = min(self.config.max_width, e[narrow] + 0.025)
        # The top face, seen from above, centres the fingers across the box and bounds their opening.
        face = points[points[:, 2] > top - 0.015] if len(points) else points
        if len(face) >= 20:
            lo, hi = np.percentile((face - c) @ R[:, narrow], [2, 98])
            if abs(lo + hi) / 2 < 0.02:
                c = c + R[:, narrow] * (lo + hi) / 2
                width = min(self.config.max_width, max(width, hi - lo + 0.02))
        out = []
        for k, s in enumerate((0.0, -0.25, 0.25)):
            pos = c + R[:, long] * s * e[long]
            pos[2] = z
            out.append(Candidate(tcp_pose(pos, -UP, R[:, narrow]), width, 1.0 - abs(s), f"narrow{k}"))
        if e[long] + 0.025 <= self.config.max_width:  # a cube-like box: the other side too
            pos = c.copy()
            pos[2] = z
            out.append(Candidate(tcp_pose(pos, -UP, R[:, long]), min(self.config.max_width, e[long] + 0.025), 0.7,
                                 "long"))
        return out

    def _rim(self, center: np.ndarray, radius: float, top: float, forbidden: np.ndarray | None,
             n: int = 16) -> list[Candidate]:
        """Top-down pinches of a rim of `radius` around `center` at height `top`, closing radially."""
        base = self._base_xy()
        toward_robot = horizontal(base - center)
        out = []
        for k in range(n):
            a = 2 * np.pi * k / n
            d = np.array([np.cos(a), np.sin(a), 0.0])
            if forbidden is not None and np.dot(d, forbidden) > np.cos(np.radians(60)):
                continue
            pos = center + radius * d
            pos[2] = top - 0.012
            score = 1.0 + 0.3 * float(np.dot(d, toward_robot))
            out.append(Candidate(tcp_pose(pos, -UP, d), 0.036, score, f"rim{k}"))
        return out

    def _rule_bowl(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        top = c[2] + e[2] / 2
        return self._rim(c, max(e[0], e[1]) / 2 - 0.003, top, None)

    def _rule_mug(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        radius = e[1] / 2
        handle_reach = max(e[0] - e[1], 0.0)
        body = c - R[:, 0] * handle_reach / 2
        top = c[2] + e[2] / 2
        return self._rim(body, radius - 0.0025, top, horizontal(R[:, 0]))

    def _flat_part_grasps(self, estimate: ObjectEstimate, points: np.ndarray, fractions: tuple[float, ...],
                          label: str) -> list[Candidate]:
        """Top-down pinches across a flat root part's y axis at fractions of its x length (scissors).

        In a 1 cm slice across the part the observed points fall into runs along y (one per blade
        where open scissors' blades part); each pinch closes on the run nearest the root's own
        points, opening to its spread plus a margin (at most 3.2 cm), so that the fingers stay
        off the other blade. The estimate places the slices; the observed points place the pinch.
        """
        R, c, e = self._root(estimate)
        if len(points) == 0:
            return []
        local = transform_points(invert_transform(estimate.T_world_part[0]), points)
        owner = part_points(estimate, points, margin=0.006)
        out = []
        for k, f in enumerate(fractions):
            x = -e[0] / 2 + f * e[0]
            in_slice = (np.abs(local[:, 0] - x) < 0.005) & (np.abs(local[:, 2]) < 0.02)
            if in_slice.sum() < 3:
                continue
            own = in_slice & (owner == 0)
            ref = float(np.median(local[own, 1])) if own.sum() >= 3 else 0.0
            ys = np.sort(local[in_slice, 1])
            runs = np.split(ys, np.nonzero(np.diff(ys) > 0.004)[0] + 1)
            run = min(runs, key=lambda r: max(r[0] - ref, ref - r[-1], 0.0))
            if len(run) < 3:
                continue
            lo, hi = float(run[0]), float(run[-1])
            width = float(np.clip(hi - lo + 0.012, 0.016, 0.032))
            pos = transform_points(estimate.T_world_part[0], np.array([[x, (lo + hi) / 2, 0.0]]))[0]
            pos[2] = FINGER_TIP + self.config.flat_clearance
            T = tcp_pose(pos, -UP, R[:, 1])
            out.append(Candidate(T, width, 1.0 - abs(f - 0.72), f"{label}{k}"))
        return out

    def _rule_scissors(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        # The blades run along the part's +x; the rings and shank fill its -x end.
        return self._flat_part_grasps(estimate, points, (0.72, 0.65, 0.8, 0.58, 0.86, 0.5, 0.92, 0.44), "blade")

    def _rule_eyeglasses(self, estimate: ObjectEstimate, points: np.ndarray) -> list[Candidate]:
        R, c, e = self._root(estimate)
        owner = part_points(estimate, points, margin=0.004)
        local = transform_points(invert_transform(estimate.T_world_part[0]), points[owner == 0])
        out = []
        for k, y in enumerate((0.0, 0.02, -0.02, 0.04, -0.04)):
            sl = local[np.abs(local[:, 1] - y) < 0.006]
            # The lenses' plane: the frame's front, whatever the hinge blocks add behind it.
            x = float(np.median(sl[:, 0])) if len(sl) >= 3 else e[0] / 2 - 0.003
            top = float(sl[:, 2].max()) if len(sl) >= 3 else e[2] / 2
            pos = transform_points(estimate.T_world_part[0], np.array([[x, y, top - 0.011]]))[0]
            pos[2] = max(pos[2], FINGER_TIP + self.config.table_clearance + 0.002)
            out.append(Candidate(tcp_pose(pos, -UP, R[:, 0]), 0.04, 1.0 - 5 * abs(y), f"frame{k}"))
        return out

    # Open tasks -------------------------------------------------------------------------------

    def _handle(self, estimate: ObjectEstimate, points: np.ndarray, part: int) -> tuple[np.ndarray, float] | None:
        """Handle centre in the part's frame from points standing out of its front (+x), and its y spread."""
        owner = part_points(estimate, points, margin=0.01)
        own = points[owner == part]
        if len(own) < 10:
            return None
        local = transform_points(invert_transform(estimate.T_world_part[part]), own)
        x_max = float(local[:, 0].max())
        front = local[local[:, 0] > x_max - 0.012]
        if len(front) < 3:
            return None
        spread = float(np.percentile(front[:, 1], 95) - np.percentile(front[:, 1], 5))
        return np.array([x_max, float(np.median(front[:, 1])), float(np.median(front[:, 2]))]), spread

    def _front_handle_grasp(self, estimate: ObjectEstimate, points: np.ndarray, part: int, fallback_z: float,
                            label: str) -> list[Candidate]:
        """Grasps of a handle on the part's front, centred across it (drawer and door handles are).

        The fingers close across the handle's horizontal bar (or knob), so the approach may pitch
        about the bar's axis; the arm reaches low handles best level and handles near its
        shoulder height from above or below.
        """
        R, c, e = self._root(estimate, part)
        found = self._handle(estimate, points, part)
        if found is not None:
            h, spread = found
            knob = spread < 0.045
            h = np.array([h[0] - (0.0045 if knob else 0.0065), 0.0, h[2]])
            width = 0.06 if knob else 0.045
        else:  # no points on the front: the category's typical handle place
            h = np.array([e[0] / 2 - 0.007, 0.0, fallback_z])
            width = 0.06
        pos = transform_points(estimate.T_world_part[part], h[None])[0]
        out = []
        for k, deg in enumerate((0.0, 20.0, -20.0, 40.0, -40.0)):
            Rp = axis_angle_to_matrix(R[:, 1], np.radians(deg))
            T = tcp_pose(pos, Rp @ -R[:, 0], Rp @ R[:, 2])
            out.append(Candidate(T, width, 1.0 - 0.003 * abs(deg), f"{label}{k}", part))
        return out

    def _rule_drawer(self, estimate: ObjectEstimate, points: np.ndarray, joint: int) -> list[Candidate]:
        part = get_category("drawer").joints[joint].child
        e = estimate.extents[part]
        return self._front_handle_grasp(estimate, points, part, -e[2] / 2 + 0.575 * e[2], "handle")

    def _rule_dishwasher(self, estimate: ObjectEstimate, points: np.ndarray, joint: int) -> list[Candidate]:
        part = get_category("dishwasher").joints[joint].child
        e = estimate.extents[part]
        return self._front_handle_grasp(estimate, points, part, e[2] / 2 - 0.05, "handle")

    @staticmethod
    def _lid_surface(local: np.ndarray, e: np.ndarray, y: float) -> tuple[float, float] | None:
        """The lid's observed front edge x and outer-surface z near `y`, or None.

        Args:
            local: (N, 3) the lid's observed points in its estimated frame. e: (3,) its extents.

        The camera sees the lid's outer face (+z) and its front edge; the fingers' place comes from
        them, so a lid estimated a few millimetres off does not put the fingers into the lid.
        """
        near = local[(np.abs(local[:, 1] - y) < 0.03) & (local[:, 0] > e[0] / 2 - 0.05)]
        if len(near) < 10:
            return None
        x_front = float(np.percentile(near[:, 0], 98))
        edge = near[near[:, 0] > x_front - 0.03]
        return x_front, float(np.percentile(edge[:, 2], 75))

    def _rule_laptop(self, estimate: ObjectEstimate, points: np.ndarray, joint: int) -> list[Candidate]:
        """Lift the lid from below: closed fingers slid flat under its front edge, then the arc.

        A pinch of the edge would need the hand's 20 cm along the closing axis to stand across
        the lid, below the table for a lid a few centimetres up; the fingertips fit under it.
        The TCP frame's x is the lid's normal, so the fingers' top faces sit just under the lid:
        its observed outer face less the estimated thickness. Where the fingers would still touch
        observed points, they slide in up to `lid_drop_steps` x 2 mm lower (the table permitting).
        """
        part = get_category("laptop").joints[joint].child
        R, c, e = self._root(estimate, part)
        cfg = self.config
        own = points[part_points(estimate, points, margin=0.01) == part]
        local = transform_points(invert_transform(estimate.T_world_part[part]), own)
        out = []
        k = 0
        for y in (0.0, 0.06, -0.06):
            x, z = e[0] / 2 - 0.012, -e[2] / 2 - FINGER_HALF_X - 0.002
            seen = self._lid_surface(local, e, y)
            if seen is not None:
                x, z = seen[0] - 0.012, seen[1] - e[2] - FINGER_HALF_X - 0.002
            # The fingers may slide in obliquely (turned about the lid's normal): the arm reaches
            # the lid's arc far better from the side than straight on.
            for deg in (0.0, 30.0, -30.0, 55.0, -55.0):
                Ry = axis_angle_to_matrix(R[:, 2], np.radians(deg))
                for drop in range(cfg.lid_drop_steps + 1):
                    pos = transform_points(estimate.T_world_part[part], np.array([[x, y, z - 0.002 * drop]]))[0]
                    T = tcp_pose(pos, Ry @ -R[:, 0], Ry @ R[:, 1])
                    if lowest_finger_z(T, 0.0) < cfg.table_clearance:
                        break
                    if finger_collisions(T, 0.0, points, cfg.pregrasp_distance) <= 2:
                        break
                out.append(Candidate(T, 0.0, 1.0 - abs(y) - 0.002 * abs(deg), f"lift{k}", part))
                k += 1
        return out

    # Choosing and checking --------------------------------------------------------------------

    def arm_height(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lowest world z per configuration of a joint path (K, 7): of the upper arm and forearm
        centre line (shoulder to wrist), and of the wrist to the hand, each (K,)."""
        import torch

        ik = self.controller.ik
        q = torch.as_tensor(np.asarray(path, dtype=np.float64).reshape(-1, 7), dtype=ik.dtype)
        with torch.no_grad():
            frames = ik.chain.forward_kinematics(q, end_only=False)
        z0 = float(self.controller.robot.T_world_base[2, 3])

        def low(names: tuple[str, ...]) -> np.ndarray:
            pts = [frames[n].get_matrix()[:, :3, 3].numpy() for n in names]
            out = np.full(q.shape[0], np.inf)
            for a, b in zip(pts[:-1], pts[1:]):
                for t in np.linspace(0.0, 1.0, 5):
                    out = np.minimum(out, ((1 - t) * a + t * b)[:, 2])
            return out + z0

        return low(("panda_link3", "panda_link4", "panda_link5")), low(("panda_link5", "panda_link7", "panda_link8"))

    def _clear(self, path: np.ndarray, wrist_floor: float | None = None) -> bool:
        """The path keeps the arm off the table: the forearm (6 cm thick) always `arm_clearance`
        above it; the wrist never lower than at the path's ends, where a low grasp brings it down,
        or than `wrist_floor` when given (an opening motion must not lower it below the grasp's)."""
        arm, wrist = self.arm_height(path)
        limit = min(self.config.arm_clearance, wrist[0], wrist[-1]) if wrist_floor is None else wrist_floor
        limit -= 0.005
        # The hand itself (20 cm across its closing axis, which stands vertical at a door's bar)
        # reaches below the wrist line: no lower than the table clearance, or than at the ends.
        hand = lowest_hand_z(self.controller.T_world_tcp_of(np.asarray(path).reshape(-1, 7)), MAX_WIDTH)
        hand_limit = min(self.config.table_clearance, hand[0], hand[-1]) - 0.005
        return bool(arm.min() >= self.config.arm_clearance and wrist.min() >= limit and hand.min() >= hand_limit)

    def posture_cost(self, q: np.ndarray) -> np.ndarray:
        """(..., 7) -> (...): low for relaxed configurations, steep near joint limits.

        The IK returns whichever branch converged; a wrist or elbow at its limit reaches the grasp
        but cannot follow a line or an arc from it, so solutions are ranked by posture.
        """
        ik = self.controller.ik
        mid, half = (ik.upper + ik.lower) / 2, (ik.upper - ik.lower) / 2
        u = (np.asarray(q) - mid) / half
        home = self.controller.robot.home_q
        return np.sum(u**8, axis=-1) + 0.3 * np.sum((np.asarray(q) - home) ** 2, axis=-1)

    def _choose(self, candidates: list[Candidate], estimate: ObjectEstimate, joint: int | None,
                start_state: float | None = None) -> GraspPlan | PlanFailure:
        cfg = self.config
        ctl = self.controller
        home = ctl.robot.home_q
        # Screen: IK of every grasp and its twin (turned by pi about the approach) in one batch,
        # from the relaxed home posture plus random restarts; keep the two best-postured branches.
        poses = []
        for c in candidates:
            poses += [c.T_world_tcp, flipped(c.T_world_tcp)]
        res = ctl.solve_ik(np.stack(poses), q_seed=home, num_restarts=cfg.ik_restarts)
        options = []
        for i, c in enumerate(candidates):
            for twin in (0, 1):
                k = 2 * i + twin
                qs = res.all_q[k][res.all_success[k]]
                if len(qs) == 0:
                    continue
                cost = self.posture_cost(qs)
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
        options.sort(key=lambda o: -o[0])
        last: PlanFailure | None = None
        partial: GraspPlan | None = None  # open tasks: the longest arc short of the goal, for a regrasp
        for _, i, twin, q_grasp in options[: cfg.max_checked]:
            c = candidates[i]
            T = c.T_world_tcp if twin == 0 else flipped(c.T_world_tcp)
            c = Candidate(T, c.width, c.score, c.label, c.part)
            checked = self._check_paths(c, q_grasp, estimate, joint, start_state)
            if isinstance(checked, GraspPlan) and not checked.partial:
                return checked
            if isinstance(checked, GraspPlan):
                if partial is None or checked.target_state > partial.target_state:
                    partial = checked
            else:
                last = checked
        if partial is not None:
            return partial
        assert last is not None
        return last

    def _check_paths(self, c: Candidate, q_grasp: np.ndarray, estimate: ObjectEstimate, joint: int | None,
                     start_state: float | None = None) -> GraspPlan | PlanFailure:
        cfg = self.config
        ctl = self.controller
        T_pre = retreat(c.T_world_tcp, cfg.pregrasp_distance)
        # Staging is for a level approach to a shut front; a door already turned down (a regrasp)
        # would put the staging pose under the handle, towards the table.
        staged = self.category in STAGED and abs(float(c.T_world_tcp[2, 2])) < np.sin(np.radians(15.0))
        T_first = retreat(T_pre, cfg.staging_distance) if staged else T_pre
        # An approach from below (a low handle) puts the pre-grasp and staging poses lower still.
        if lowest_hand_z(np.stack([T_pre, T_first]), c.width).min() < cfg.table_clearance:
            return PlanFailure(Reason.COLLISION, f"{c.label}: the hand would be in the table before the approach")
        res = ctl.solve_ik(T_first, q_seed=q_grasp, num_restarts=0)
        if not res.success[0]:
            return PlanFailure(Reason.IK_FAILURE, f"{c.label}: {'staging' if staged else 'pre-grasp'} pose not reachable")
        q = res.q[0]
        q_first = q.copy()
        q_now = ctl.robot.joint_positions()
        phases = [Phase("open", PhaseKind.OPEN, width=c.width)]
        first = "staging" if staged else "pregrasp"
        if self._clear(np.linspace(q_now, q, 20)):
            phases.append(Phase(first, PhaseKind.MOVE, T_world_tcp=T_first))
        else:  # the free motion would sweep the arm through the table: go via a pose above
            T_via = raised(T_first, cfg.via_height)
            rv = ctl.solve_ik(T_via, q_seed=q, num_restarts=0)
            if not rv.success[0] or not self._clear(np.linspace(q_now, rv.q[0], 20)):
                return PlanFailure(Reason.COLLISION, f"{c.label}: the free motion to it would hit the table")
            path, failure = ctl.plan_linear(T_first, q_start=rv.q[0])
            if failure is not None or not self._clear(path):
                return PlanFailure(Reason.IK_FAILURE, f"{c.label}: no straight descent from above")
            q_first = rv.q[0]
            q = path[-1]
            phases += [Phase("via", PhaseKind.MOVE, T_world_tcp=T_via), Phase(first, PhaseKind.LINEAR, T_world_tcp=T_first)]
        if staged:
            path, failure = ctl.plan_linear(T_pre, q_start=q)
            if failure is not None:
                return PlanFailure(failure.reason, f"{c.label} to the pre-grasp: {failure.detail}")
            if not self._clear(np.concatenate([[q], path])):
                return PlanFailure(Reason.COLLISION, f"{c.label}: the arm would touch the table on the way to the pre-grasp")
            q = path[-1]
            phases.append(Phase("pregrasp", PhaseKind.LINEAR, T_world_tcp=T_pre))
        path, failure = ctl.plan_linear(c.T_world_tcp, q_start=q)
        if failure is not None:
            return PlanFailure(failure.reason, f"{c.label} approach: {failure.detail}")
        if not self._clear(np.concatenate([[q_first], path])):
            return PlanFailure(Reason.COLLISION, f"{c.label}: the arm would touch the table on the approach")
        q_at = path[-1]
        push = c.label.startswith(PUSH_LABELS)
        phases.append(Phase("approach", PhaseKind.LINEAR, T_world_tcp=c.T_world_tcp))
        if not push:
            phases.append(Phase("close", PhaseKind.CLOSE))
        T_part_tcp = invert_transform(estimate.T_world_part[c.part]) @ c.T_world_tcp
        grasp = Grasp(c.T_world_tcp, c.width, c.score)
        if self.spec.task == "pick":
            T_lift = raised(c.T_world_tcp, cfg.lift_height)
            _, failure = ctl.plan_linear(T_lift, q_start=q_at)
            if failure is not None:
                return PlanFailure(failure.reason, f"{c.label} lift: {failure.detail}")
            phases += [Phase("lift", PhaseKind.LINEAR, T_world_tcp=T_lift),
                       Phase("hold", PhaseKind.HOLD, duration=cfg.hold_time)]
            return GraspPlan(Plan(tuple(phases), grasp), c, q_at, T_part_tcp, q_first=q_first,
                             table_contact=c.label.startswith(FLAT_LABELS))
        target, follow, partial = self._check_arc(c, q_at, estimate, joint, start_state)
        if isinstance(target, PlanFailure):
            return target
        return GraspPlan(Plan(tuple(phases), grasp), c, q_at, T_part_tcp, joint, target, q_first=q_first, push=push,
                         follow=follow, partial=partial)

    def _check_arc(self, c: Candidate, q_at: np.ndarray, estimate: ObjectEstimate, joint: int,
                   start_state: float | None = None) -> tuple[float | PlanFailure, float, bool]:
        """The joint state to drive to, the hand's follow fraction and whether the arc falls short
        of the goal (a regrasp must finish it), from IK along the whole motion.

        Each follow fraction (`hand_follow`) is tried in order; an arc that stops being followable
        is accepted up to its last reachable waypoint when that still clears the success threshold
        by `min_margin_*`, and the longest such arc wins. Failing that, an arc that gets at least
        `min_regrasp_progress` of the way is returned as partial.
        """
        cfg = self.config
        ctl = self.controller
        target = self.target_state(estimate, joint, start_state)
        enough = self.sufficient_state(estimate, joint, start_state)
        revolute = estimate.joint_type[joint] == "revolute"
        follows = cfg.hand_follow if revolute and self.category in SLIDING_GRASP else (1.0,)
        state = float(estimate.joint_state[joint])
        best: tuple[float, float] | None = None
        longest: tuple[float, float] = (state, 1.0)
        first_failure: PlanFailure | None = None
        wrist_floor = min(cfg.actuation_wrist_clearance, float(self.arm_height(q_at[None])[1][0]))
        for follow in follows:
            goal = target
            if (1.0 - follow) * (target - state) > cfg.max_relative_turn + 1e-9:
                goal = state + cfg.max_relative_turn / (1.0 - follow)
            waypoints = self.actuation_waypoints(c.T_world_tcp, estimate, joint, goal, follow)
            reached, q = state, q_at
            failure: PlanFailure | None = None
            for k, (T, s_k) in enumerate(waypoints):
                path, fail = ctl.plan_linear(T, q_start=q)
                if fail is not None:
                    failure = PlanFailure(fail.reason, f"{c.label} actuation segment {k}: {fail.detail}")
                    break
                if not self._clear(path, wrist_floor):
                    failure = PlanFailure(Reason.COLLISION,
                                          f"{c.label} actuation segment {k}: the arm would touch the table")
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

    # Actuation --------------------------------------------------------------------------------

    def _open_goal(self, estimate: ObjectEstimate, joint: int, margin_revolute: float, margin_prismatic: float,
                   start_state: float | None) -> float:
        cfg = self.config
        j = self.spec.joints[joint]
        state = float(estimate.joint_state[joint]) if start_state is None else float(start_state)
        revolute = j.type == "revolute"
        need = max(cfg.open_fraction * max(j.upper - state, 0.0),
                   cfg.min_open_revolute if revolute else cfg.min_open_prismatic)
        margin = margin_revolute if revolute else margin_prismatic
        return float(min(state + need + margin, j.upper - (0.03 if revolute else 0.008)))

    def target_state(self, estimate: ObjectEstimate, joint: int, start_state: float | None = None) -> float:
        """The joint state to drive to: past the success threshold by a margin, inside the limit.

        The threshold counts from `start_state` (the state the episode found the joint in, as
        first estimated) when given, else from the estimate's state.
        """
        cfg = self.config
        return self._open_goal(estimate, joint, cfg.open_margin_revolute, cfg.open_margin_prismatic, start_state)

    def sufficient_state(self, estimate: ObjectEstimate, joint: int, start_state: float | None = None) -> float:
        """The least joint state worth stopping at: the success threshold plus `min_margin_*`."""
        cfg = self.config
        return self._open_goal(estimate, joint, cfg.min_margin_revolute, cfg.min_margin_prismatic, start_state)

    def actuation_waypoints(self, T_world_tcp: np.ndarray, estimate: ObjectEstimate, joint: int, target: float,
                            follow: float = 1.0) -> list[tuple[np.ndarray, float]]:
        """(TCP pose, joint state) pairs from `T_world_tcp` that move the grasped part along the
        estimated joint to `target`, the hand turning by `follow` times the hinge's rotation."""
        cfg = self.config
        typ = estimate.joint_type[joint]
        axis, origin = estimate.joint_axis[joint], estimate.joint_origin[joint]
        state = float(estimate.joint_state[joint])
        delta = target - state
        if delta <= 0:
            return []
        step = cfg.arc_step if typ == "revolute" else cfg.line_step
        n = max(1, int(np.ceil(delta / step)))
        return [(hand_motion(typ, axis, origin, delta * k / n, T_world_tcp, follow), state + delta * k / n)
                for k in range(1, n + 1)]


def hand_motion(joint_type: str, axis: np.ndarray, origin: np.ndarray, amount: float, T_world_tcp: np.ndarray,
                follow: float = 1.0) -> np.ndarray:
    """(4, 4) the TCP pose after the part moves by `amount` about its joint, the TCP carried with
    the part and turned back about the joint axis, through the TCP, by (1 - follow) * amount."""
    T = joint_motion(joint_type, axis, origin, amount) @ T_world_tcp
    if joint_type == "revolute" and follow != 1.0:
        a = np.asarray(axis, dtype=np.float64)
        T[:3, :3] = axis_angle_to_matrix(a / np.linalg.norm(a), -(1.0 - follow) * amount) @ T[:3, :3]
    return T


def joint_motion(joint_type: str, axis: np.ndarray, origin: np.ndarray, amount: float) -> np.ndarray:
    """(4, 4) world motion of a part turned (radians) or slid (metres) by `amount` about a joint line."""
    axis = np.asarray(axis, dtype=np.float64)
    if joint_type == "revolute":
        R = axis_angle_to_matrix(axis / np.linalg.norm(axis), amount)
        return make_transform(R, origin - R @ origin)
    return make_transform(np.eye(3), axis / np.linalg.norm(axis) * amount)


__all__ = ["GraspPlanner", "PlannerConfig", "Candidate", "GraspPlan", "PlanFailure", "tcp_pose", "joint_motion", "hand_motion",
           "finger_collisions", "lowest_finger_z", "part_points"]
