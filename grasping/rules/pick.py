"""Grasp rules of the pick categories (world frame).

- can: top-down around the top of the body, any yaw; side grasps around the middle.
- bottle: side grasps around the lower body; top-down on the cap.
- can or bottle lying down (its estimated symmetry axis more than 35 deg from vertical, either
  way): top-down across the body, fingers closing across the horizontal part of that axis; a
  bottle's grasps keep to its body, away from the neck. One standing on its top is treated as
  upright (the symmetry axis is what the rule reads, not which end is up).
- box: top-down across the narrower horizontal side, whichever face the estimate puts up (lying
  boxes too).
- bowl: top-down pinch of the rim wall, one finger inside, fingers closing radially; upright only
  (a toppled bowl lies rim down, with no wall a finger can get inside). Held at one point of
  its rim, a bowl may tip and hang from the fingers: its pick lifts it by its diameter.
- mug: the same rim pinch on the body (the box less the handle's reach at +x), away from the handle;
  on its side, across the body as a lying can; upside down, top-down across the body.
- scissors: top-down across the lower (root) blade, where the observed points of that part lie,
  fingers clear of every other observed point (both blades together only where they touch);
  lifted by the scissors' reach from the pinch, which they swing down about.
- eyeglasses: top-down across the bridge of the front frame (the root part), clear of the temples.
"""
from __future__ import annotations

import numpy as np

from grasping.estimators import ObjectEstimate
from grasping.gripper import FINGER_TIP, UP, horizontal, tcp_pose
from grasping.plan_types import Candidate
from grasping.success import SuccessConfig
from grasping.rules import (RuleContext, axis_upright, observed_top, part_points, register_rule, root,
                            side_grasps, top_down_ring)
from sim.geometry import invert_transform, transform_points


def _cylinder(R: np.ndarray, estimate: ObjectEstimate) -> tuple[np.ndarray, float, float, float]:
    """Axis point at the bottom, diameter, height, bottom z of an upright solid of revolution
    whose box has rotation `R` (z up) and the estimate's centre and extents."""
    _, c, e = root(estimate)
    diameter = float(max(e[0], e[1]))
    bottom = c - R[:, 2] * e[2] / 2
    return bottom, diameter, float(e[2]), float(bottom[2])


# Where along a lying body the fingers close, as fractions of its length from the box centre
# towards its estimated top (+z), best first: a bottle's neck and shoulder lie at +z.
LYING_OFFSETS: dict[str, tuple[float, ...]] = {"can": (0.0, -0.2, 0.2), "bottle": (-0.15, 0.0, -0.3)}


def _lying_cylinder(estimate: ObjectEstimate, ctx: RuleContext, offsets: tuple[float, ...],
                    centre: np.ndarray | None = None, diameter: float | None = None) -> list[Candidate]:
    """A solid of revolution on its side: top-down across the body, fingers closing perpendicular
    to the estimated symmetry axis (its horizontal part), at `offsets` of the length along it.

    Args:
        estimate: the axis is part 0's z. ctx: the planner's settings.
        offsets: fractions of the length from `centre` towards the estimated top, best first.
        centre: (3,) the body's centre (default the box centre). diameter: the body's (default the
            box's larger horizontal extent).
    """
    R, c, e = root(estimate)
    c = c if centre is None else np.asarray(centre, dtype=np.float64)
    axis = horizontal(R[:, 2])
    dia = float(max(e[0], e[1])) if diameter is None else float(diameter)
    closing = np.cross(UP, axis)
    out = []
    for k, s in enumerate(offsets):
        pos = c + axis * s * e[2]
        pos[2] = max(pos[2] + 0.3 * dia - 0.01, 0.013)
        out.append(Candidate(tcp_pose(pos, -UP, closing), min(ctx.config.max_width, dia + 0.02),
                             0.6 - abs(s - offsets[0]), f"lying{k}"))
    return out


@register_rule("can")
def can(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    R = axis_upright(R)
    if R is None:
        return _lying_cylinder(estimate, ctx, LYING_OFFSETS["can"])
    bottom, dia, h, _ = _cylinder(R, estimate)
    top = observed_top(estimate, points)
    width = min(ctx.config.max_width, dia + 0.02)
    out = top_down_ring(c, max(top - 0.016, 0.012), width, "top", 1.0)
    out += side_grasps(c, float(np.clip(bottom[2] + 0.5 * h, ctx.config.min_side_height, top - 0.015)),
                       width, "side", 0.8, ctx.base)
    return out


@register_rule("bottle")
def bottle(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    R = axis_upright(R)
    if R is None:
        return _lying_cylinder(estimate, ctx, LYING_OFFSETS["bottle"])
    bottom, dia, h, _ = _cylinder(R, estimate)
    width = min(ctx.config.max_width, dia + 0.02)
    out = side_grasps(c, float(np.clip(bottom[2] + 0.3 * h, ctx.config.min_side_height, bottom[2] + 0.5 * h)),
                      width, "side", 1.0, ctx.base)
    out += top_down_ring(c, observed_top(estimate, points) - 0.011, 0.06, "cap", 0.7)
    return out


@register_rule("box")
def box(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    max_width = ctx.config.max_width
    # The box's vertical axis is the one most aligned with world z; grasp across the narrower other.
    up = int(np.argmax(np.abs(R[2])))
    others = [a for a in range(3) if a != up]
    narrow, long = sorted(others, key=lambda a: e[a])
    top = observed_top(estimate, points)
    z = max(top - 0.02, 0.013)
    width = min(max_width, e[narrow] + 0.025)
    # The top face, seen from above, centres the fingers across the box and bounds their opening.
    face = points[points[:, 2] > top - 0.015] if len(points) else points
    if len(face) >= 20:
        lo, hi = np.percentile((face - c) @ R[:, narrow], [2, 98])
        if abs(lo + hi) / 2 < 0.02:
            c = c + R[:, narrow] * (lo + hi) / 2
            width = min(max_width, max(width, hi - lo + 0.02))
    out = []
    for k, s in enumerate((0.0, -0.25, 0.25)):
        pos = c + R[:, long] * s * e[long]
        pos[2] = z
        out.append(Candidate(tcp_pose(pos, -UP, R[:, narrow]), width, 1.0 - abs(s), f"narrow{k}"))
    if e[long] + 0.025 <= max_width:  # a cube-like box: the other side too
        pos = c.copy()
        pos[2] = z
        out.append(Candidate(tcp_pose(pos, -UP, R[:, long]), min(max_width, e[long] + 0.025), 0.7, "long"))
    return out


def _rim(center: np.ndarray, radius: float, top: float, forbidden: np.ndarray | None, base: np.ndarray,
         n: int = 16, lift: float = 0.0) -> list[Candidate]:
    """Top-down pinches of a rim of `radius` around `center` at height `top`, closing radially
    (each lifting at least `lift`)."""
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
        out.append(Candidate(tcp_pose(pos, -UP, d), 0.036, score, f"rim{k}", lift=lift))
    return out


# Clearance of a hanging object's lowest point over the success height after the lift.
HANG_MARGIN = 0.05


def hanging_lift(reach: float, top: float) -> float:
    """How far to lift an object held at one point (at height `top`: a bowl's rim, a scissors
    blade) so that, swung down under the fingers until it hangs from them, its far side (`reach`
    away from that point) still clears the pick success height."""
    return SuccessConfig().pick_height + HANG_MARGIN + reach - top


@register_rule("bowl")
def bowl(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    top = c[2] + e[2] / 2
    diameter = max(e[0], e[1])
    # Pinched at one point of a wide rim the bowl tips and hangs: lift it by its diameter.
    return _rim(c, diameter / 2 - 0.003, top, None, ctx.base, lift=hanging_lift(diameter, top))


@register_rule("mug")
def mug(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    radius = e[1] / 2
    handle_reach = max(e[0] - e[1], 0.0)
    body = c - R[:, 0] * handle_reach / 2
    if axis_upright(R) is None:  # on its side: across the body, as a lying can
        return _lying_cylinder(estimate, ctx, (0.0, -0.25, 0.25), centre=body, diameter=e[1])
    if R[2, 2] < 0:  # upside down: the closed bottom is up, so across the body from above
        top = observed_top(estimate, points)
        return top_down_ring(body, max(top - 0.016, 0.012), min(ctx.config.max_width, e[1] + 0.02), "body", 0.8)
    top = c[2] + e[2] / 2
    return _rim(body, radius - 0.0025, top, horizontal(R[:, 0]), ctx.base)


# A flat part's pinch of one blade: the opening's range (m), and the clearance a side between a
# pad and the observed points it closes on.
FLAT_PINCH_WIDTH = (0.016, 0.032)
FLAT_PINCH_MARGIN = 0.006


def _flat_part_grasps(estimate: ObjectEstimate, points: np.ndarray, fractions: tuple[float, ...], label: str,
                      ctx: RuleContext) -> list[Candidate]:
    """Top-down pinches across a flat root part's y axis at fractions of its x length (scissors).

    In a 1 cm slice across the part the observed points fall into runs along y (one per blade
    where open scissors' blades part); each pinch closes on the run that holds the root's own
    points (where the root's estimated box holds points of several runs, the lowest: the root
    blade lies on the table, the other rests on it at the pivot), opening to its spread plus
    `FLAT_PINCH_MARGIN` a side, so that the fingers stay off the other blade. A run too wide for
    `FLAT_PINCH_WIDTH` with those margins (both blades touching in the slice, near the pivot) is
    pinched whole, ranked after every single-blade pinch: clipped to the opening, the fingers
    would land on the blades' edges and jam the close. The estimate places the slices; the
    observed points place the pinch. Each pinch lifts the part by its reach from the pinch
    (`hanging_lift`).
    """
    R, c, e = root(estimate)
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
        idx = np.nonzero(in_slice)[0]
        idx = idx[np.argsort(local[idx, 1])]
        runs = np.split(idx, np.nonzero(np.diff(local[idx, 1]) > 0.004)[0] + 1)
        owned = [r for r in runs if np.count_nonzero(owner[r] == 0) >= 3]
        if len(owned) > 1:
            # The root's box holds points of both blades: the root is the one lying on the table.
            run = min(owned, key=lambda r: float(np.median(points[r, 2])))
        elif owned:
            run = owned[0]
        else:
            run = min(runs, key=lambda r: max(local[r[0], 1], -local[r[-1], 1], 0.0))  # nearest the root's axis
        if len(run) < 3:
            continue
        lo, hi = float(local[run[0], 1]), float(local[run[-1], 1])
        width = max(hi - lo + 2 * FLAT_PINCH_MARGIN, FLAT_PINCH_WIDTH[0])
        score = 1.0 - abs(f - 0.72)
        if width > FLAT_PINCH_WIDTH[1]:
            # Both blades in one run (touching near the pivot): pinched together, after the rest.
            if width > ctx.config.max_width:
                continue
            score -= 1.0
        pos = transform_points(estimate.T_world_part[0], np.array([[x, (lo + hi) / 2, 0.0]]))[0]
        pos[2] = FINGER_TIP + ctx.config.flat_clearance
        T = tcp_pose(pos, -UP, R[:, 1])
        # Pinched off its centre of mass the part swings down about the fingers' closing line:
        # lift it so that its far end, hanging below the pinch, still clears the success height.
        reach = float(np.linalg.norm(points[:, :2] - pos[:2], axis=1).max())
        out.append(Candidate(T, width, score, f"{label}{k}", lift=hanging_lift(reach, float(pos[2]))))
    return out


@register_rule("scissors")
def scissors(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    # The blades run along the part's +x; the rings and shank fill its -x end.
    return _flat_part_grasps(estimate, points, (0.72, 0.65, 0.8, 0.58, 0.86, 0.5, 0.92, 0.44), "blade", ctx)


@register_rule("eyeglasses")
def eyeglasses(estimate: ObjectEstimate, points: np.ndarray, ctx: RuleContext) -> list[Candidate]:
    R, c, e = root(estimate)
    owner = part_points(estimate, points, margin=0.004)
    local = transform_points(invert_transform(estimate.T_world_part[0]), points[owner == 0])
    out = []
    for k, y in enumerate((0.0, 0.02, -0.02, 0.04, -0.04)):
        sl = local[np.abs(local[:, 1] - y) < 0.006]
        # The lenses' plane: the frame's front, whatever the hinge blocks add behind it.
        x = float(np.median(sl[:, 0])) if len(sl) >= 3 else e[0] / 2 - 0.003
        top = float(sl[:, 2].max()) if len(sl) >= 3 else e[2] / 2
        pos = transform_points(estimate.T_world_part[0], np.array([[x, y, top - 0.011]]))[0]
        pos[2] = max(pos[2], FINGER_TIP + ctx.config.table_clearance + 0.002)
        out.append(Candidate(tcp_pose(pos, -UP, R[:, 0]), 0.04, 1.0 - 5 * abs(y), f"frame{k}"))
    return out
