"""Every category's grasp rule on a synthetic estimate and point cloud, no simulator: the registry,
and geometric properties of the candidates (inside the estimated box, openings the hand has)."""
from __future__ import annotations

import numpy as np
import pytest

from grasping.estimators import ObjectEstimate
from grasping.gripper import FINGER_HALF_X, UP
from grasping.plan_types import PlannerConfig
from grasping.planner import GraspPlanner
from grasping.rules import GRASP_RULES, RuleContext, register_rule, rule_for
from grasping.rules.opening import (ALONG_BAR_CLEARANCE, ALONG_BAR_MAX, ALONG_BAR_PITCHES,
                                    FALLBACK_TURNS, HANDLE_PITCHES, along_bar_offsets)
from sim.categories import CATEGORIES, get_category
from sim.geometry import axis_angle_to_matrix, invert_transform, make_transform, transform_points

CONFIG = PlannerConfig()
FACING_ROBOT = axis_angle_to_matrix(UP, np.pi)  # part +x (its front) towards the robot at the origin


def grid(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], step: float = 0.005) -> np.ndarray:
    axes = [np.arange(lo, hi + 1e-9, step) if hi > lo else np.array([lo]) for lo, hi in (x, y, z)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def estimate(parts: list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]], joints: int = 0,
             joint_type: str = "revolute") -> ObjectEstimate:
    return ObjectEstimate(
        T_world_part=np.stack([make_transform(R, np.asarray(t, float)) for R, t, _ in parts]),
        extents=np.asarray([e for _, _, e in parts], dtype=np.float64), joint_type=(joint_type,) * joints,
        joint_axis=np.tile([0.0, 1.0, 0.0], (joints, 1)), joint_origin=np.zeros((joints, 3)),
        joint_state=np.zeros(joints))


def box_surface(est: ObjectEstimate, p: int, faces: str = "+z", step: float = 0.005) -> np.ndarray:
    """(N, 3) world points on the named faces of part p's box ("+z": top, "+x": front, ...)."""
    e = est.extents[p] / 2
    out = []
    for face in faces.split(","):
        axis, sign = "xyz".index(face[1]), 1.0 if face[0] == "+" else -1.0
        ranges = [(-e[a], e[a]) for a in range(3)]
        ranges[axis] = (sign * e[axis], sign * e[axis])
        out.append(grid(*ranges, step=step))
    return transform_points(est.T_world_part[p], np.concatenate(out))


def scene(category: str) -> tuple[ObjectEstimate, np.ndarray]:
    """A plausible estimate of one object 45 to 60 cm in front of the robot and the points seen of it."""
    I3 = np.eye(3)
    if category in ("can", "bottle"):
        h, d = (0.12, 0.066) if category == "can" else (0.22, 0.07)
        est = estimate([(I3, (0.45, 0.10, h / 2), (d, d, h))])
        return est, box_surface(est, 0, "+z,-x")
    if category == "box":
        est = estimate([(axis_angle_to_matrix(UP, 0.3), (0.45, -0.05, 0.07), (0.16, 0.06, 0.14))])
        return est, box_surface(est, 0, "+z,-y")
    if category == "bowl":
        est = estimate([(I3, (0.45, 0.0, 0.03), (0.16, 0.16, 0.06))])
        return est, box_surface(est, 0, "+z")
    if category == "mug":  # the handle's reach (e_x - e_y = 3.5 cm) at +x
        est = estimate([(I3, (0.45, 0.05, 0.05), (0.12, 0.085, 0.10))])
        return est, box_surface(est, 0, "+z")
    if category == "scissors":
        est = estimate([(I3, (0.45, 0.0, 0.003), (0.16, 0.012, 0.006)), (I3, (0.49, 0.041, 0.003), (0.08, 0.012, 0.006))],
                       joints=1)
        return est, np.concatenate([box_surface(est, 0, "+z", 0.002), box_surface(est, 1, "+z", 0.002)])
    if category == "eyeglasses":  # the frame 14 cm wide, the temples folded behind it
        frame = (FACING_ROBOT, (0.45, 0.0, 0.0225), (0.02, 0.14, 0.045))
        temples = [(FACING_ROBOT, (0.50, y, 0.01), (0.08, 0.01, 0.02)) for y in (0.06, -0.06)]
        est = estimate([frame, *temples], joints=2)
        return est, np.concatenate([box_surface(est, 0, "+x,+z"), box_surface(est, 1, "+z"), box_surface(est, 2, "+z")])
    if category == "drawer":  # the top drawer's front with a 10 cm bar standing 2.5 cm out of it
        cabinet = (FACING_ROBOT, (0.65, 0.0, 0.2), (0.3, 0.4, 0.4))
        drawers = [(FACING_ROBOT, (0.64, 0.0, z), (0.28, 0.36, 0.1)) for z in (0.33, 0.2, 0.07)]
        est = estimate([cabinet, *drawers], joints=3, joint_type="prismatic")
        front = transform_points(est.T_world_part[1], grid((0.12, 0.12), (-0.17, 0.17), (-0.04, 0.04)))
        bar = transform_points(est.T_world_part[1], grid((0.145, 0.145), (-0.05, 0.05), (-0.005, 0.005), 0.0025))
        return est, np.concatenate([front, bar])
    if category == "dishwasher":  # nothing seen of the door: the typical handle place
        est = estimate([(FACING_ROBOT, (0.7, 0.0, 0.3), (0.5, 0.55, 0.6)), (FACING_ROBOT, (0.44, 0.0, 0.3), (0.03, 0.55, 0.58))],
                       joints=1)
        return est, np.zeros((0, 3))
    if category == "laptop":
        est = estimate([(I3, (0.45, 0.0, 0.01), (0.3, 0.2, 0.02)), (I3, (0.45, 0.0, 0.025), (0.3, 0.2, 0.01))], joints=1)
        return est, box_surface(est, 1, "+z,+x")
    raise AssertionError(f"no synthetic scene for {category}")


def inside(est: ObjectEstimate, part: int, point: np.ndarray, margin: float) -> bool:
    local = transform_points(invert_transform(est.T_world_part[part]), point[None])[0]
    return bool(np.all(np.abs(local) <= est.extents[part] / 2 + margin))


def test_every_category_has_exactly_one_registered_rule():
    assert sorted(GRASP_RULES) == sorted(CATEGORIES)
    for category in CATEGORIES:
        assert rule_for(category) is GRASP_RULES[category]


def test_unknown_category_is_a_one_line_error():
    with pytest.raises(ValueError, match=r"no grasp rule for category 'teapot' \(rules exist for: bottle, ") as info:
        rule_for("teapot")
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="already has a grasp rule"):
        register_rule("can")(lambda estimate, points, ctx: [])


def test_a_registered_rule_is_what_the_planner_calls():
    calls = []

    @register_rule("test-category")
    def rule(estimate, points, ctx):
        calls.append(ctx)
        return []

    try:
        assert rule_for("test-category") is rule
        planner = GraspPlanner("can", None)
        planner.rule = rule_for("test-category")  # a category needs a sim spec too; the rule is all that is swapped
        est, points = scene("can")
        assert planner.candidates(est, points) == [] and calls[0].config is planner.config
    finally:
        GRASP_RULES.pop("test-category")


@pytest.mark.parametrize("category", sorted(CATEGORIES))
def test_rule_candidates_lie_in_the_estimated_box_with_an_opening_the_hand_has(category):
    est, points = scene(category)
    task = get_category(category).task
    candidates = GRASP_RULES[category](est, points, RuleContext(CONFIG, joint=0 if task == "open" else None))
    assert candidates, category
    assert len({c.label for c in candidates}) == len(candidates)  # labels name candidates in an episode
    for c in candidates:
        R, p = c.T_world_tcp[:3, :3], c.T_world_tcp[:3, 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert 0.0 <= c.width <= CONFIG.max_width + 1e-9, (c.label, c.width)
        if category == "laptop":  # closed fingers slid under the lid's front edge, not into it
            local = transform_points(invert_transform(est.T_world_part[1]), p[None])[0]
            assert abs(local[0]) < est.extents[1][0] / 2 and local[2] < -est.extents[1][2] / 2, c.label
        else:
            assert inside(est, c.part, p, 0.005 if category != "drawer" else 0.03), (c.label, p)


@pytest.mark.parametrize("category", ["can", "bottle"])
def test_upright_cylinders_close_horizontally_around_the_body(category):
    est, points = scene(category)
    diameter = est.extents[0][0]
    for c in GRASP_RULES[category](est, points, RuleContext(CONFIG)):
        closing, approach = c.T_world_tcp[:3, 1], c.T_world_tcp[:3, 2]
        assert abs(closing[2]) < 1e-9  # the pads meet the upright body along vertical lines
        assert approach[2] < 0  # from above or pitched down, never from below
        if c.label.startswith(("top", "side")):
            assert c.width >= min(diameter + 0.02, CONFIG.max_width) - 1e-9
        np.testing.assert_allclose(c.T_world_tcp[:2, 3], est.T_world_part[0][:2, 3], atol=1e-9)


def test_lying_can_is_grasped_across_its_axis_from_above():
    R = axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), np.pi / 2)  # body axis along world x
    est = estimate([(R, (0.45, 0.0, 0.033), (0.066, 0.066, 0.12))])
    candidates = GRASP_RULES["can"](est, np.zeros((0, 3)), RuleContext(CONFIG))
    assert [c.label for c in candidates] == ["lying0", "lying1", "lying2"]
    for c in candidates:
        assert c.T_world_tcp[:3, 2] @ -UP == pytest.approx(1.0)
        assert abs(c.T_world_tcp[:3, 1] @ R[:, 2]) < 1e-9  # closing across the body


def lying(axis: np.ndarray, extra_yaw: float = 0.0) -> np.ndarray:
    """(3, 3) a rotation whose z (the symmetry axis) is the horizontal unit `axis`."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    x = np.array([0.0, 0.0, 1.0])
    R = np.stack([x, np.cross(z, x), z], axis=-1)
    return R @ axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), extra_yaw)


@pytest.mark.parametrize("category", ["can", "bottle"])
@pytest.mark.parametrize("heading_deg", [0.0, 35.0, 120.0])
def test_lying_cylinders_follow_the_estimated_axis_whatever_its_heading(category, heading_deg):
    a = np.radians(heading_deg)
    axis = np.array([np.cos(a), np.sin(a), 0.0])
    h, d = (0.12, 0.066) if category == "can" else (0.2, 0.06)
    est = estimate([(lying(axis), (0.45, 0.05, d / 2), (d, d, h))])
    candidates = GRASP_RULES[category](est, np.zeros((0, 3)), RuleContext(CONFIG))
    assert candidates and all(c.label.startswith("lying") for c in candidates)
    centre = est.T_world_part[0][:3, 3]
    for c in candidates:
        assert c.T_world_tcp[:3, 2] @ -UP == pytest.approx(1.0)  # from above
        assert abs(c.T_world_tcp[:3, 1] @ axis) < 1e-9  # closing across the estimated axis
        along = (c.T_world_tcp[:3, 3] - centre) @ axis
        assert abs(along) <= 0.3 * h + 1e-9  # on the body, not past its ends
        assert d / 2 < c.T_world_tcp[2, 3] < d  # the pads straddle the body's upper half
        assert c.width == pytest.approx(min(d + 0.02, CONFIG.max_width))
    best = max(candidates, key=lambda c: c.score)
    along = (best.T_world_tcp[:3, 3] - centre) @ axis
    if category == "bottle":  # the neck lies at +z: the best grasp is on the body, towards the foot
        assert along < -0.01
    else:
        assert abs(along) < 1e-9


def test_a_can_standing_on_its_top_is_grasped_as_an_upright_one():
    est, points = scene("can")
    flipped = estimate([(est.T_world_part[0][:3, :3] @ np.diag([1.0, -1.0, -1.0]), est.T_world_part[0][:3, 3],
                         tuple(est.extents[0]))])
    up = GRASP_RULES["can"](est, points, RuleContext(CONFIG))
    down = GRASP_RULES["can"](flipped, points, RuleContext(CONFIG))
    assert [c.label for c in down] == [c.label for c in up]
    for a, b in zip(up, down):
        np.testing.assert_allclose(a.T_world_tcp, b.T_world_tcp, atol=1e-9)


def test_a_leaning_estimate_counts_as_lying():
    tilt = axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), np.radians(50.0))
    est = estimate([(tilt, (0.45, 0.0, 0.05), (0.066, 0.066, 0.12))])
    assert all(c.label.startswith("lying") for c in GRASP_RULES["can"](est, np.zeros((0, 3)), RuleContext(CONFIG)))
    nearly = axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), np.radians(20.0))
    est = estimate([(nearly, (0.45, 0.0, 0.06), (0.066, 0.066, 0.12))])
    assert not any(c.label.startswith("lying") for c in GRASP_RULES["can"](est, np.zeros((0, 3)), RuleContext(CONFIG)))


def test_a_lying_box_is_grasped_from_above_across_its_narrower_horizontal_side():
    # Toppled onto its long side: the box's z (14 cm) lies along world y, its x (4 cm) points up.
    R = np.stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], axis=-1)
    est = estimate([(R, (0.45, 0.0, 0.02), (0.04, 0.06, 0.14))])
    points = box_surface(est, 0, "+x")  # the face now on top
    candidates = GRASP_RULES["box"](est, points, RuleContext(CONFIG))
    assert candidates
    for c in candidates:
        assert c.T_world_tcp[:3, 2] @ -UP == pytest.approx(1.0)
        assert abs(c.T_world_tcp[:3, 1] @ R[:, 1]) == pytest.approx(1.0)  # across the 6 cm side
        assert c.T_world_tcp[2, 3] < 0.04  # below the top face, on the lying box
    assert max(candidates, key=lambda c: c.score).width == pytest.approx(min(0.06 + 0.025, CONFIG.max_width))


def test_a_mug_on_its_side_is_grasped_across_its_body_not_its_handle():
    axis = np.array([0.0, 1.0, 0.0])
    R = lying(axis)  # handle (+x) pointing up
    est = estimate([(R, (0.45, 0.0, 0.05), (0.12, 0.085, 0.10))])
    body = est.T_world_part[0][:3, 3] - R[:, 0] * (0.12 - 0.085) / 2
    for c in GRASP_RULES["mug"](est, np.zeros((0, 3)), RuleContext(CONFIG)):
        assert c.label.startswith("lying")
        assert abs(c.T_world_tcp[:3, 1] @ axis) < 1e-9
        assert c.T_world_tcp[2, 3] == pytest.approx(max(body[2] + 0.3 * 0.085 - 0.01, 0.013))


def test_rim_pinches_close_radially_and_keep_off_the_mug_handle():
    for category in ("bowl", "mug"):
        est, points = scene(category)
        centre = est.T_world_part[0][:3, 3]
        for c in GRASP_RULES[category](est, points, RuleContext(CONFIG)):
            radial = c.T_world_tcp[:3, 3] - centre
            radial[2] = 0.0
            if category == "bowl":
                assert np.linalg.norm(radial) == pytest.approx(0.08 - 0.003)
                np.testing.assert_allclose(c.T_world_tcp[:3, 1], radial / np.linalg.norm(radial), atol=1e-9)
                # Hanging from the pinch, the far rim (16 cm away) must clear the 10 cm success
                # height with 5 cm to spare: the rim (at 6 cm) rises 0.10 + 0.05 + 0.16 - 0.06.
                assert c.lift == pytest.approx(0.25)
            else:  # the handle sits at the box's +x
                assert c.T_world_tcp[:3, 1] @ est.T_world_part[0][:3, 0] <= np.cos(np.radians(60)) + 1e-9


def test_drawer_handle_grasp_is_on_the_bar_and_closes_vertically():
    est, points = scene("drawer")
    (level,) = [c for c in GRASP_RULES["drawer"](est, points, RuleContext(CONFIG, joint=0)) if c.label == "handle0"]
    local = transform_points(invert_transform(est.T_world_part[1]), level.T_world_tcp[:3, 3][None])[0]
    np.testing.assert_allclose(local, [0.145 - 0.0065, 0.0, 0.0], atol=1e-6)  # centred across the bar
    assert level.part == 1 and level.width == pytest.approx(0.045)
    np.testing.assert_allclose(level.T_world_tcp[:3, 2], -est.T_world_part[1][:3, 0], atol=1e-9)  # into the front
    np.testing.assert_allclose(level.T_world_tcp[:3, 1], est.T_world_part[1][:3, 2], atol=1e-9)  # closing vertically



def test_handle_fallbacks_rank_below_the_centred_grasps_and_keep_the_fingers_on_the_bar():
    est, points = scene("drawer")  # the bar spans 10 cm across (|y| <= 0.05)
    candidates = GRASP_RULES["drawer"](est, points, RuleContext(CONFIG, joint=0))
    centred = [c for c in candidates if "-alt" not in c.label]
    fallbacks = [c for c in candidates if "-alt" in c.label]
    assert [c.label for c in centred] == [f"handle{k}" for k in range(len(HANDLE_PITCHES))]
    assert len(fallbacks) == len(FALLBACK_TURNS) + 4 * len(ALONG_BAR_PITCHES)
    assert max(c.score for c in fallbacks) <= min(c.score for c in centred) - 0.35  # checked after them all
    R = est.T_world_part[1][:3, :3]
    along = []
    for c in fallbacks:
        local = transform_points(invert_transform(est.T_world_part[1]), c.T_world_tcp[:3, 3][None])[0]
        assert local[0] == pytest.approx(0.145 - 0.0065) and local[2] == pytest.approx(0.0, abs=1e-9)
        assert abs(local[1]) + FINGER_HALF_X <= 0.05 - ALONG_BAR_CLEARANCE + 0.005  # inside the bar's ends
        assert c.T_world_tcp[:3, 2] @ -R[:, 0] >= np.cos(np.radians(30.0)) - 1e-9  # still into the front
        assert abs(c.T_world_tcp[:3, 1] @ R[:, 1]) < 1e-9  # fingers close across the bar
        along.append(round(float(local[1]), 4))
    assert max(along) > 0.02 and min(along) < -0.02


def test_a_knob_gets_turned_fallbacks_but_none_along_it():
    est, points = scene("drawer")
    front = points[transform_points(invert_transform(est.T_world_part[1]), points)[:, 0] < 0.13]
    knob = transform_points(est.T_world_part[1], grid((0.14, 0.145), (-0.01, 0.01), (-0.01, 0.01), 0.0025))
    candidates = GRASP_RULES["drawer"](est, np.concatenate([front, knob]), RuleContext(CONFIG, joint=0))
    fallbacks = [c for c in candidates if "-alt" in c.label]
    assert len(fallbacks) == len(FALLBACK_TURNS) and all(c.width == pytest.approx(0.06) for c in candidates)
    centre = candidates[0].T_world_tcp[:3, 3]
    for c in fallbacks:
        np.testing.assert_allclose(c.T_world_tcp[:3, 3], centre, atol=1e-9)


def test_along_bar_offsets_fit_the_fingers_between_the_bar_ends():
    assert along_bar_offsets(0.05) == ()  # 2.5 cm half-spread: no room beside the middle
    offsets = along_bar_offsets(0.12)
    reach = 0.06 - FINGER_HALF_X - ALONG_BAR_CLEARANCE
    assert offsets == pytest.approx((reach / 2, -reach / 2, reach, -reach))
    assert max(along_bar_offsets(0.4)) == pytest.approx(ALONG_BAR_MAX)


def test_a_handle_standing_out_of_the_estimated_box_is_found():
    """A door whose estimated box ends at its face: the bar 2 cm out of it is still the handle."""
    est, _ = scene("dishwasher")  # the door's front (+x) is its face, 1.5 cm from its centre
    face = grid((0.015, 0.015), (-0.25, 0.25), (-0.28, 0.28), 0.01)
    bar = grid((0.035, 0.035), (-0.1, 0.1), (0.235, 0.245), 0.0025)
    points = transform_points(est.T_world_part[1], np.concatenate([face, bar]))
    (level,) = [c for c in GRASP_RULES["dishwasher"](est, points, RuleContext(CONFIG, joint=0)) if c.label == "handle0"]
    local = transform_points(invert_transform(est.T_world_part[1]), level.T_world_tcp[:3, 3][None])[0]
    np.testing.assert_allclose(local, [0.035 - 0.0065, 0.0, 0.24], atol=1e-6)


def test_stray_points_in_front_of_a_handle_do_not_move_the_grasp():
    """Two clumps of stray points 5 mm farther out than the drawer's bar: one away from the height of
    handles, one too small (9 points) to set the front. The grasp stays on the bar."""
    est, points = scene("drawer")
    (expected,) = [c for c in GRASP_RULES["drawer"](est, points, RuleContext(CONFIG, joint=0)) if c.label == "handle0"]
    low = transform_points(est.T_world_part[1], grid((0.15, 0.15), (0.1, 0.15), (-0.045, -0.035), 0.0025))
    few = transform_points(est.T_world_part[1], grid((0.15, 0.15), (-0.12, -0.11), (0.0, 0.01), 0.005))
    (found,) = [c for c in GRASP_RULES["drawer"](est, np.concatenate([points, low, few]), RuleContext(CONFIG, joint=0))
                if c.label == "handle0"]
    np.testing.assert_allclose(found.T_world_tcp[:3, 3], expected.T_world_tcp[:3, 3], atol=2e-3)
    assert found.width == pytest.approx(0.045)  # a bar (its points spread 10 cm across), not a knob


def _turned_door(state: float) -> tuple[ObjectEstimate, np.ndarray]:
    """The synthetic dishwasher with its door turned `state` rad down about its bottom edge, and
    the points of the door's inner face (the side the camera above then sees)."""
    est, _ = scene("dishwasher")
    hinge = np.array([0.0, 1.0, 0.0])  # world y, the door's bottom front edge (FACING_ROBOT: -y in its frame)
    T = est.T_world_part[1].copy()
    origin = transform_points(T, np.array([[0.015, 0.0, -0.29]]))[0]
    turn = make_transform(axis_angle_to_matrix(hinge, -state), origin - axis_angle_to_matrix(hinge, -state) @ origin)
    parts = est.T_world_part.copy()
    parts[1] = turn @ T
    door = ObjectEstimate(parts, est.extents, est.joint_type, np.array([hinge]), np.array([origin]), np.array([state]))
    inner = transform_points(parts[1], grid((-0.015, -0.015), (-0.27, 0.27), (-0.29, 0.29), 0.01))
    return door, inner


def test_a_door_turned_down_is_also_pressed_on_its_inner_face_from_above():
    closed, points = _turned_door(0.0)
    rule = GRASP_RULES["dishwasher"]
    assert not [c for c in rule(closed, points, RuleContext(CONFIG, joint=0)) if c.label.startswith("press")]
    door, points = _turned_door(np.radians(40.0))
    presses = [c for c in rule(door, points, RuleContext(CONFIG, joint=0)) if c.label.startswith("press")]
    assert len(presses) == 18
    R = door.T_world_part[1][:3, :3]
    normal = -R[:, 0]  # out of the inner face: 40 deg above the horizontal
    assert normal[2] == pytest.approx(np.sin(np.radians(40.0)), abs=1e-9)
    for c in presses:
        assert c.width == 0.0 and c.part == 1
        approach = c.T_world_tcp[:3, 2]
        tilt = np.degrees(np.arccos(np.clip(approach @ -normal, -1, 1)))
        assert tilt <= 30.0 + 1e-6 and approach[2] < -np.sin(np.radians(40.0)) + 1e-9  # into the face, downwards
        tip = transform_points(invert_transform(door.T_world_part[1]), (c.T_world_tcp[:3, 3] + 0.0088 * approach)[None])[0]
        assert tip[0] == pytest.approx(-0.015 - 0.006, abs=1e-6)  # 6 mm off the observed inner face
        assert 0.29 - 0.08 - 1e-6 <= tip[2] <= 0.29 - 0.05 + 0.01  # 5 to 8 cm below the observed top edge
    # The fingertips stand clear of the face they will push.
    planner = GraspPlanner("dishwasher", None)
    kept = planner.candidates(door, points, joint=0)
    assert {c.label for c in kept if c.label.startswith("press")} == {c.label for c in presses}
