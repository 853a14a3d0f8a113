"""Grasp rules of the open tasks (world frame); the joint to open is `RuleContext.joint`.

- drawer, dishwasher: horizontal grasp of the handle (points standing out of the part's front),
  fingers closing vertically; a dishwasher door already turned down is also pressed open from
  above (closed fingers on its inner face);
- laptop: closed fingers slid flat under the lid's front edge, which they then push up.
The opening motion itself (an arc about the hinge or a line along the slide) is the
feasibility checks' (`grasping.feasibility.check_arc`).
"""
from __future__ import annotations

import numpy as np

from grasping.estimators import ObjectEstimate
from grasping.gripper import FINGER_HALF_X, FINGER_TIP, finger_collisions, lowest_finger_z, tcp_pose
from grasping.plan_types import Candidate
from grasping.rules import RuleContext, part_points, register_rule, root
from sim.categories import get_category
from sim.geometry import axis_angle_to_matrix, invert_transform, transform_points


def _joint(ctx: RuleContext) -> int:
    return 0 if ctx.joint is None else int(ctx.joint)


# The handle search: points of the part up to HANDLE_MARGIN outside its estimated box (a box
# 2 cm off would leave the handle out), within HANDLE_WINDOW of the part's height of where the
# category puts handles, and its front as the HANDLE_RANK-th farthest of them (a few stray
# points, from a mask's errors or the tub behind a door, do not set it).
HANDLE_MARGIN = 0.03
HANDLE_WINDOW = 0.3
HANDLE_RANK = 20


def _handle(estimate: ObjectEstimate, points: np.ndarray, part: int, expected_z: float) -> tuple[np.ndarray, float] | None:
    """Handle centre in the part's frame from points standing out of its front (+x), and its y spread.

    `expected_z`: the category's typical handle height in the part's frame; only points within
    `HANDLE_WINDOW` of the part's height of it are searched. On a door turned far down the
    handle faces away from the camera and the front found is the door's top edge, which the
    fingers close on as they would on the bar.
    """
    owner = part_points(estimate, points, margin=HANDLE_MARGIN)
    local = transform_points(invert_transform(estimate.T_world_part[part]), points[owner == part])
    local = local[np.abs(local[:, 2] - expected_z) <= HANDLE_WINDOW * estimate.extents[part][2]]
    if len(local) < max(10, HANDLE_RANK):
        return None
    x_front = float(np.partition(local[:, 0], len(local) - HANDLE_RANK)[len(local) - HANDLE_RANK])
    front = local[local[:, 0] > x_front - 0.012]
    spread = float(np.percentile(front[:, 1], 95) - np.percentile(front[:, 1], 5))
    return np.array([x_front, float(np.median(front[:, 1])), float(np.median(front[:, 2]))]), spread


# The handle grasps' approach pitches about the bar's axis (deg), the level one first.
HANDLE_PITCHES = (0.0, 20.0, -20.0, 40.0, -40.0)
# Fallbacks, ranked FALLBACK_PENALTY below every grasp above so that they are checked only when
# none of those reaches the handle or finds its path: the arm's reach is uneven where low handles
# sit (a level grasp just out of reach can be reached pitched by 10 deg or turned about the
# vertical), and a neighbour may block the corridor to a bar's middle but not to its side.
# Among them, the farther along the bar the lower (1 per metre off the middle).
# (pitch, yaw) turns at the middle, yaw about the fingers' closing axis:
FALLBACK_TURNS = ((10.0, 0.0), (-10.0, 0.0), (0.0, 15.0), (0.0, -15.0), (0.0, 30.0), (0.0, -30.0))
# Along a bar (not a knob): offsets to half-way and all the way to where the fingers stay
# ALONG_BAR_CLEARANCE inside the bar's observed ends (its posts stand there), with these pitches.
ALONG_BAR_PITCHES = (0.0, 20.0, -20.0)
ALONG_BAR_CLEARANCE = 0.012
ALONG_BAR_MAX = 0.08
FALLBACK_PENALTY = 0.5


def along_bar_offsets(spread: float) -> tuple[float, ...]:
    """Offsets (m) off a bar's middle for a bar whose observed points spread `spread` (m) across:
    half-way and all the way to the farthest place the fingers fit, each side; none on a short bar."""
    reach = min(spread / 2 - FINGER_HALF_X - ALONG_BAR_CLEARANCE, ALONG_BAR_MAX)
    return () if reach < 0.01 else (reach / 2, -reach / 2, reach, -reach)


def front_handle_grasps(estimate: ObjectEstimate, points: np.ndarray, part: int, expected_z: float,
                        label: str) -> list[Candidate]:
    """Grasps of a handle on the part's front, centred across it (drawer and door handles are).

    The fingers close across the handle's horizontal bar (or knob), so the approach may pitch
    about the bar's axis; the arm reaches low handles best level and handles near its
    shoulder height from above or below. Labels: `{label}{k}` for the k-th of `HANDLE_PITCHES`,
    `{label}-alt{n}` for the fallbacks (`FALLBACK_TURNS`, then `along_bar_offsets`).
    """
    R, c, e = root(estimate, part)
    found = _handle(estimate, points, part, expected_z)
    offsets: tuple[float, ...] = ()
    if found is not None:
        h, spread = found
        knob = spread < 0.045
        h = np.array([h[0] - (0.0045 if knob else 0.0065), 0.0, h[2]])
        width = 0.06 if knob else 0.045
        if not knob:
            offsets = along_bar_offsets(spread)
    else:  # no points on the front: the category's typical handle place
        h = np.array([e[0] / 2 - 0.007, 0.0, expected_z])
        width = 0.06

    def grasp(y: float, pitch: float, yaw: float, name: str, fallback: bool) -> Candidate:
        """`y` (m) along the bar off its middle, pitched about the bar and turned about the closing axis (deg)."""
        pos = transform_points(estimate.T_world_part[part], (h + np.array([0.0, y, 0.0]))[None])[0]
        Rp = axis_angle_to_matrix(R[:, 1], np.radians(pitch))
        Ry = axis_angle_to_matrix(R[:, 2], np.radians(yaw))
        T = tcp_pose(pos, Ry @ Rp @ -R[:, 0], Rp @ R[:, 2])
        score = 1.0 - 0.003 * (abs(pitch) + abs(yaw))
        return Candidate(T, width, score - FALLBACK_PENALTY - abs(y) if fallback else score, name, part)

    centred = [grasp(0.0, deg, 0.0, f"{label}{k}", False) for k, deg in enumerate(HANDLE_PITCHES)]
    turns = [(0.0, pitch, yaw) for pitch, yaw in FALLBACK_TURNS]
    turns += [(y, deg, 0.0) for y in offsets for deg in ALONG_BAR_PITCHES]
    fallbacks = [grasp(y, pitch, yaw, f"{label}-alt{n}", True) for n, (y, pitch, yaw) in enumerate(turns)]
    return centred + fallbacks


@register_rule("drawer")
def drawer(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    part = get_category("drawer").joints[_joint(ctx)].child
    e = estimate.extents[part]
    return front_handle_grasps(estimate, points, part, -e[2] / 2 + 0.575 * e[2], "handle")


# A door turned at least PRESS_FROM (rad) down is also pressed open from above: its handle then
# faces away from the arm, low and far, while its inner face looks up at it.
PRESS_FROM = 0.35
PRESS_GAP = 0.006  # fingertips off the inner face before the press
PRESS_DEPTHS = (0.05, 0.08)  # contact below the door's top edge, along the door
PRESS_TILTS = (30.0, 15.0, 0.0)  # approach, from the face's normal towards straight down (deg)


def door_presses(estimate: ObjectEstimate, points: np.ndarray, part: int, joint: int, label: str) -> list[Candidate]:
    """Closed fingers on the inner face of a door turned down, near its top edge: the opening
    arc then pushes the door further down (a push, like the laptop's lid lift).

    The door's frame: +x its outer face, y along the hinge, +z towards its top edge. The inner
    face and the top edge come from the observed points where there are enough of them (the
    camera sees both once the door is turned down), else from the estimated box.
    """
    R, _, e = root(estimate, part)
    normal = -R[:, 0]  # out of the inner face
    hinge = estimate.joint_axis[joint] / np.linalg.norm(estimate.joint_axis[joint])
    down = np.array([0.0, 0.0, -1.0])
    if float(normal @ -down) <= 0.0:  # the inner face does not look up: nothing to press
        return []
    own = points[part_points(estimate, points, margin=HANDLE_MARGIN) == part]
    local = transform_points(invert_transform(estimate.T_world_part[part]), own)
    upper = local[local[:, 2] > 0.0]
    x_inner = float(np.median(upper[:, 0])) if len(upper) >= 50 else -e[0] / 2
    z_top = float(np.percentile(upper[:, 2], 98)) if len(upper) >= 50 else e[2] / 2
    # Approaches turned about the hinge from the face's inward normal towards straight down, no further.
    full = float(np.arccos(np.clip(float(-normal @ down), -1.0, 1.0)))
    sign = 1.0 if float(np.cross(-normal, down) @ hinge) >= 0.0 else -1.0
    approaches = [axis_angle_to_matrix(hinge, sign * min(np.radians(deg), full)) @ -normal for deg in PRESS_TILTS]
    out = []
    for depth in PRESS_DEPTHS:
        for y in (0.0, 0.06, -0.06):
            contact = transform_points(estimate.T_world_part[part], np.array([[x_inner, y, z_top - depth]]))[0]
            tip = contact + PRESS_GAP * normal
            for deg, approach in zip(PRESS_TILTS, approaches):
                T = tcp_pose(tip - FINGER_TIP * approach, approach, hinge)
                score = 0.9 - 0.002 * deg - 0.5 * abs(y) - 0.3 * (depth - PRESS_DEPTHS[0])
                out.append(Candidate(T, 0.0, score, f"{label}{len(out)}", part))
    return out


@register_rule("dishwasher")
def dishwasher(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    """The door's handle; once the door is turned PRESS_FROM down, also presses on its inner face."""
    j = _joint(ctx)
    part = get_category("dishwasher").joints[j].child
    e = estimate.extents[part]
    out = front_handle_grasps(estimate, points, part, e[2] / 2 - 0.05, "handle")
    if len(estimate.joint_state) > j and float(estimate.joint_state[j]) >= PRESS_FROM:
        out += door_presses(estimate, points, part, j, "press")
    return out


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


@register_rule("laptop")
def laptop(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    """Lift the lid from below: closed fingers slid flat under its front edge, then the arc.

    A pinch of the edge would need the hand's 20 cm along the closing axis to stand across
    the lid, below the table for a lid a few centimetres up; the fingertips fit under it.
    The TCP frame's x is the lid's normal, so the fingers' top faces sit just under the lid:
    its observed outer face less the estimated thickness. Where the fingers would still touch
    observed points, they slide in up to `lid_drop_steps` x 2 mm lower (the table permitting).
    """
    part = get_category("laptop").joints[_joint(ctx)].child
    R, c, e = root(estimate, part)
    cfg = ctx.config
    own = points[part_points(estimate, points, margin=0.01) == part]
    local = transform_points(invert_transform(estimate.T_world_part[part]), own)
    out = []
    k = 0
    for y in (0.0, 0.06, -0.06):
        x, z = e[0] / 2 - 0.012, -e[2] / 2 - FINGER_HALF_X - 0.002
        seen = _lid_surface(local, e, y)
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
