"""Generators of the articulated categories: laptop, eyeglasses, scissors, dishwasher, drawer.

Each generator is pure geometry: `(instance_id) -> ObjectModel` with parts in the order of the
category's `part_names` and one joint line per `JointSpec` (sim.categories.registry), all
randomness from `make_rng(category, instance_id)`. Every part is built at rest (state 0, closed)
in the canonical frame (z up, +x front); `ObjectModel.centered()` then puts the origin at the
centre of the rest-state box. Hollow parts (cabinet, drawer boxes, dishwasher tub) are made of
panels, so each convex piece collides exactly.
"""
from __future__ import annotations

import numpy as np
import trimesh

from sim.categories import features as F
from sim.categories import shapes
from sim.categories.model import Feature, ObjectModel, Part, random_color
from sim.geometry import joint_transform
from sim.seeding import make_rng

# Densities (kg/m^3): laptop parts average aluminium, glass and electronics; acetate frames;
# scissors average steel blades and plastic rings; cabinets of thin wood/plastic panels.
LAPTOP_DENSITY = 1100.0
FRAME_DENSITY = 1300.0
SCISSORS_DENSITY = 4000.0
PANEL_DENSITY = 550.0

# Gap (m) between a moving part and its housing, so nothing touches at rest.
GAP = 0.002


def laptop(instance_id: int) -> ObjectModel:
    """Base slab (optionally on feet) and a lid hinged along the base's back top edge.

    Joint `lid_hinge`: axis -y through the lid's back bottom edge; a positive state lifts the lid's
    front edge (0 closed flat on the base).
    """
    rng = make_rng("laptop", instance_id)
    width = rng.uniform(0.25, 0.35)
    depth = width * rng.uniform(0.62, 0.74)
    base_t = rng.uniform(0.012, 0.022)
    lid_t = rng.uniform(0.005, 0.010)
    corner = rng.uniform(0.003, 0.015)
    # A lid a little deeper than the base gives a fingertip something to catch when opening.
    overhang = rng.uniform(0.0, 0.006)
    foot_h = rng.uniform(0.002, 0.004) if rng.random() < 0.6 else 0.0

    base = [shapes.extrude(shapes.rounded_rectangle(depth, width, corner), foot_h, foot_h + base_t, "z")]
    if foot_h > 0:
        foot_r = rng.uniform(0.004, 0.008)
        for sx in (-1, 1):
            for sy in (-1, 1):
                base.append(shapes.frustum(foot_r, foot_r, 0.0, foot_h + 0.0005, 12,
                                           xy=(sx * (depth / 2 - 0.02), sy * (width / 2 - 0.02))))
    z_lid = foot_h + base_t + 0.001
    lid = [shapes.extrude(shapes.rounded_rectangle(depth + overhang, width, corner), z_lid, z_lid + lid_t, "z",
                          offset=(overhang / 2, 0.0, 0.0))]

    parts = (
        Part(tuple(base), random_color(rng, [(0.75, 0.75, 0.78), (0.2, 0.2, 0.22), (0.85, 0.8, 0.75)]), LAPTOP_DENSITY),
        Part(tuple(lid), random_color(rng, [(0.7, 0.7, 0.74), (0.15, 0.15, 0.17), (0.8, 0.78, 0.76)]), LAPTOP_DENSITY),
    )
    feats = {
        F.HANDLE: Feature([[depth / 2 + overhang, 0.0, z_lid + lid_t / 2]], (1,)),
        F.BASE_FRONT: Feature([[depth / 2, 0.0, foot_h + base_t / 2]], (0,)),
    }
    return ObjectModel(parts, joint_axes=[[0.0, -1.0, 0.0]], joint_origins=[[-depth / 2, 0.0, z_lid]],
                       features=feats).centered()


def eyeglasses(instance_id: int) -> ObjectModel:
    """Front frame (lenses, rims, bridge, nose pads, hinge blocks) and two temples folded behind it.

    The frame stands upright in the y-z plane, lenses facing +x. Joints `left_hinge` (axis -z) and
    `right_hinge` (axis +z) sit on the hinge blocks behind the frame's outer ends; state 0 has both
    temples folded flat behind the lenses (left one nearer), pi/2 has them pointing back (-x).
    """
    rng = make_rng("eyeglasses", instance_id)
    width = rng.uniform(0.125, 0.145)
    bridge = rng.uniform(0.014, 0.022)
    end_w = rng.uniform(0.006, 0.010)
    lens_w = (width - bridge - 2 * end_w) / 2
    lens_h = rng.uniform(0.030, min(0.050, 0.95 * lens_w))
    lens_n = rng.uniform(2.0, 5.0)  # 2 round ... 5 almost rectangular
    frame_t = rng.uniform(0.003, 0.005)
    rim_style = ("full", "half", "rimless")[int(rng.integers(3))]
    rim_r = rng.uniform(0.0012, 0.002)
    hinge_depth = rng.uniform(0.006, 0.010)
    z_hinge = lens_h * rng.uniform(0.15, 0.35)

    frame: list = []
    for side in (-1, 1):
        yc = side * (bridge / 2 + lens_w / 2)
        frame.append(shapes.extrude(shapes.superellipse(lens_w, lens_h, lens_n, 24), -0.001, 0.001, "x", offset=(0.0, yc, 0.0)))
        if rim_style != "rimless":
            outline = shapes.superellipse(lens_w + rim_r, lens_h + rim_r, lens_n, 16)
            if rim_style == "half":
                outline = outline[outline[:, 1] >= -1e-9]  # the top half: a browline frame
            path = np.stack([np.zeros(len(outline)), outline[:, 0] + yc, outline[:, 1]], axis=1)
            frame += shapes.tube(path, frame_t / 2, sides=6, hint=np.array([1.0, 0.0, 0.0]), radius_b=rim_r,
                                 closed=rim_style == "full")
        # Nose pad on the inner lower edge, standing back from the lens.
        frame.append(shapes.box_between((-frame_t / 2 - 0.007, side * (bridge / 2 + 0.001) - 0.0015, -lens_h * 0.25 - 0.005),
                                        (-frame_t / 2 + 0.001, side * (bridge / 2 + 0.001) + 0.0015, -lens_h * 0.25 + 0.005)))
        # Hinge block from the lens's outer edge to the frame's end, reaching back to the hinge.
        y0, y1 = sorted((side * (width / 2 - end_w - 0.002), side * width / 2))
        frame.append(shapes.box_between((-frame_t / 2 - hinge_depth - 0.002, y0, z_hinge - 0.0035),
                                        (frame_t / 2, y1, z_hinge + 0.0035)))
    z_bridge = lens_h * rng.uniform(0.1, 0.3)
    arch = rng.uniform(0.002, 0.008)
    by = np.linspace(-bridge / 2 - 0.002, bridge / 2 + 0.002, 5)
    bridge_path = np.stack([np.zeros(5), by, z_bridge + arch * (1 - (2 * by / (bridge + 0.004)) ** 2)], axis=1)
    frame += shapes.tube(bridge_path, frame_t / 2, sides=6, hint=np.array([1.0, 0.0, 0.0]), radius_b=max(rim_r, 0.0015))

    # Temples are built open (pointing -x) and folded into the rest state about their hinge.
    bend_len = rng.uniform(0.025, 0.04)
    bend = rng.uniform(0.35, 0.7)  # ear bend, radians below horizontal
    x_h, y_h = -frame_t / 2 - hinge_depth, width / 2 - 0.002
    # Folded, a temple must not reach past the far hinge, or it would stick out of the frame's width.
    bend_reach = bend_len / 2 * (np.cos(bend / 2) + np.cos(bend))
    straight = min(rng.uniform(0.09, 0.115), 2 * y_h - 0.004 - bend_reach)
    bar_w = rng.uniform(0.0018, 0.003)
    bar_h = (rng.uniform(0.004, 0.008), rng.uniform(0.0025, 0.004))  # at the hinge, at the ear
    temples, axes, origins = [], [], []
    # The left temple folds nearer the lenses, the right one behind it, so folded they do not cross.
    for side, offset in ((1, bar_w / 2 + 0.001), (-1, 1.5 * bar_w + 0.0025)):
        hinge = np.array([x_h, side * y_h, z_hinge])
        axis = np.array([0.0, 0.0, -float(side)])  # both open outwards and back
        pieces = _open_temple(hinge, side, offset, straight, bend_len, bend, bar_w, bar_h)
        temples.append(shapes.transformed(pieces, joint_transform("revolute", axis, hinge, -np.pi / 2)))
        axes.append(axis)
        origins.append(hinge)

    frame_color = random_color(rng, [(0.05, 0.05, 0.05), (0.45, 0.25, 0.1), (0.7, 0.7, 0.72), (0.6, 0.1, 0.15)])
    parts = (
        Part(tuple(frame), frame_color, FRAME_DENSITY),
        Part(tuple(temples[0]), frame_color, FRAME_DENSITY),
        Part(tuple(temples[1]), frame_color, FRAME_DENSITY),
    )
    feats = {F.GRASP: Feature([[0.0, 0.0, z_bridge + arch]], (0,))}
    return ObjectModel(parts, joint_axes=axes, joint_origins=origins, features=feats).centered()


def _open_temple(hinge: np.ndarray, side: int, offset: float, straight: float, bend_len: float, bend: float,
                 bar_w: float, bar_h: tuple[float, float]) -> list[trimesh.Trimesh]:
    """An eyeglass temple in its open pose (pointing -x from `hinge` (3,)), as convex pieces.

    The bar runs `offset` outside the hinge (towards `side` * y); a connector joins it to the
    hinge; the last `bend_len` bends down by `bend` radians in two steps. `bar_h` is the bar's
    height at the hinge and at the ear.
    """
    x_h, z_h = hinge[0], hinge[2]
    yb = hinge[1] + side * offset

    def section(x: float, z: float, half_h: float) -> np.ndarray:
        return np.array([[x, yb + sy * bar_w / 2, z + sz * half_h] for sy in (-1, 1) for sz in (-1, 1)])

    y0, y1 = sorted((hinge[1] - side * 0.0015, yb + side * bar_w / 2))
    pieces = [shapes.box_between((x_h - 0.007, y0, z_h - bar_h[0] / 2), (x_h + 0.0015, y1, z_h + bar_h[0] / 2)),
              shapes.hull(np.concatenate([section(x_h - 0.005, z_h, bar_h[0] / 2), section(x_h - straight, z_h, bar_h[1] / 2)]))]
    p = np.array([x_h - straight, z_h])
    for angle in (bend / 2, bend):
        q = p + bend_len / 2 * np.array([-np.cos(angle), -np.sin(angle)])
        pieces.append(shapes.hull(np.concatenate([section(p[0], p[1], bar_h[1] / 2), section(q[0], q[1], bar_h[1] / 2)])))
        p = q
    return pieces


def scissors(instance_id: int) -> ObjectModel:
    """Two blades lying flat, stacked at the pivot, each with a finger ring; tips point +x.

    Joint `pivot`: axis +z through the screw; a positive state swings the upper blade's tip to +y
    and its ring (on -y) further out, opening both blades and handles (0 closed).
    """
    rng = make_rng("scissors", instance_id)
    length = rng.uniform(0.12, 0.20)
    blade_len = length * rng.uniform(0.5, 0.62)
    handle_len = length - blade_len
    t = rng.uniform(0.0018, 0.0028)
    blade_w = rng.uniform(0.010, 0.016)
    tip_w = rng.uniform(0.001, 0.004)
    ring_bar = rng.uniform(0.0025, 0.0035)
    ring_h = rng.uniform(0.005, 0.008)
    screw_r = rng.uniform(0.003, 0.0045)
    big_ring = rng.uniform(1.0, 1.3)  # the lower blade's ring may be the larger finger loop

    outline = np.array([[-0.012, -blade_w / 2], [-0.012, blade_w / 2], [blade_len * 0.5, blade_w * 0.42],
                        [blade_len - 0.006, tip_w / 2], [blade_len, 0.0], [blade_len - 0.006, -tip_w / 2],
                        [blade_len * 0.5, -blade_w * 0.42]])
    parts_pieces, rings = [], []
    for k, side in enumerate((1, -1)):  # part 0: lower blade, ring on +y; part 1: upper blade, ring on -y
        z0 = k * t
        scale = big_ring if k == 0 else 1.0
        ax = float(np.clip(rng.uniform(0.011, 0.02) * scale, 0.008, (handle_len - 0.015) / 2 - ring_bar))
        ay = rng.uniform(0.008, 0.012) * scale
        xc = -(handle_len - ax - 2 * ring_bar)
        yc = side * (ay + 2 * ring_bar + rng.uniform(0.0, 0.004))
        pieces = [shapes.extrude(outline, z0, z0 + t, "z")]
        # Shank: from the blade root at its own level down to the ring on the table.
        root = np.array([[x, y, z] for x in (-0.012, -0.004) for y in (-blade_w / 2, blade_w / 2) for z in (z0, z0 + t)])
        attach = np.array([[xc + ax * 0.6 + dx, yc - side * ay * 0.5 + dy, z]
                           for dx in (-0.004, 0.004) for dy in (-0.003, 0.003) for z in (0.0, ring_h)])
        pieces.append(shapes.hull(np.concatenate([root, attach])))
        a = np.linspace(0.0, 2 * np.pi, 14, endpoint=False)
        ring_path = np.stack([xc + (ax + ring_bar) * np.cos(a), yc + (ay + ring_bar) * np.sin(a),
                              np.full_like(a, ring_h / 2)], axis=1)
        pieces += shapes.tube(ring_path, ring_h / 2, sides=8, hint=np.array([0.0, 0.0, 1.0]), radius_b=ring_bar, closed=True)
        if k == 0:
            pieces.append(shapes.frustum(screw_r, screw_r, 0.0, 2 * t + 0.001, 16))
        parts_pieces.append(pieces)
        rings.append([xc, yc, ring_h / 2])

    color = random_color(rng, [(0.1, 0.1, 0.1), (0.8, 0.2, 0.2), (0.2, 0.4, 0.8), (0.7, 0.7, 0.72)])
    parts = tuple(Part(tuple(p), color, SCISSORS_DENSITY) for p in parts_pieces)
    feats = {F.GRASP: Feature([[blade_len * 0.35, 0.0, t]], (0,)), F.HANDLE: Feature(rings, (0, 1))}
    return ObjectModel(parts, joint_axes=[[0.0, 0.0, 1.0]], joint_origins=[[0.0, 0.0, t]], features=feats).centered()


def dishwasher(instance_id: int) -> ObjectModel:
    """A tabletop dishwasher: panel tub with racks on a base slab, and a front door hinged at its bottom.

    Joint `door_hinge`: axis +y along the door's outer bottom edge; a positive state tips the
    door's top forward and down (0 closed, 1.4 rad almost level). The base slab lifts the hinge so
    the open door and its handle clear the table.
    """
    rng = make_rng("dishwasher", instance_id)
    height = rng.uniform(0.30, 0.45)
    width = rng.uniform(0.28, 0.40)
    depth = rng.uniform(0.28, 0.40)
    panel = rng.uniform(0.008, 0.014)
    base_h = rng.uniform(0.025, 0.04)
    door_t = rng.uniform(0.02, 0.035)
    hx, hy = depth / 2, width / 2
    x_door = hx - door_t  # inner face of the closed door

    body = [
        shapes.box_between((-hx, -hy, 0.0), (hx, hy, base_h)),
        shapes.box_between((-hx, -hy, base_h), (-hx + panel, hy, height)),
        shapes.box_between((-hx, hy - panel, base_h), (x_door - GAP, hy, height)),
        shapes.box_between((-hx, -hy, base_h), (x_door - GAP, -hy + panel, height)),
        shapes.box_between((-hx, -hy, height - panel), (x_door - GAP, hy, height)),
    ]
    # Wire racks: a frame of thin bars with a few cross bars; a second rack on half the instances.
    rack_levels = [rng.uniform(0.3, 0.45)] + ([rng.uniform(0.6, 0.75)] if rng.random() < 0.5 else [])
    for level in rack_levels:
        lo = (-hx + panel + 0.01, -hy + panel + 0.01, base_h + level * (height - base_h))
        body += _wire_rack(lo, (x_door - 0.015, hy - panel - 0.01), int(rng.integers(3, 7)))

    z_door = base_h + GAP
    door = [shapes.box_between((x_door, -hy + GAP, z_door), (hx, hy - GAP, height))]
    strip_h, strip_out = 0.0, 0.0
    if rng.random() < 0.6:  # control panel strip across the top of the door
        strip_h, strip_out = rng.uniform(0.03, 0.055), rng.uniform(0.004, 0.01)
        door.append(shapes.box_between((hx - 0.001, -hy + GAP, height - strip_h), (hx + strip_out, hy - GAP, height)))
    bar_r = rng.uniform(0.005, 0.008)
    standoff = strip_out + bar_r + rng.uniform(0.018, 0.024)  # finger room behind the bar
    z_handle = height - strip_h - rng.uniform(0.02, 0.035)
    handle_c = np.array([hx + standoff, 0.0, z_handle])
    door += shapes.bar_handle(handle_c, width * rng.uniform(0.4, 0.75), "y", "+x", standoff, bar_r,
                              bar_r * 0.8, square=rng.random() < 0.4)

    parts = (
        Part(tuple(body), random_color(rng, [(0.92, 0.92, 0.92), (0.3, 0.3, 0.32), (0.7, 0.7, 0.72)]), PANEL_DENSITY),
        Part(tuple(door), random_color(rng, [(0.8, 0.8, 0.82), (0.15, 0.15, 0.15), (0.95, 0.95, 0.95)]), PANEL_DENSITY),
    )
    feats = {F.HANDLE: Feature([handle_c], (1,))}
    return ObjectModel(parts, joint_axes=[[0.0, 1.0, 0.0]], joint_origins=[[hx, 0.0, z_door]], features=feats).centered()


def _wire_rack(lo: tuple[float, float, float], hi: tuple[float, float], cross_bars: int) -> list[trimesh.Trimesh]:
    """A horizontal rack at height lo[2] spanning x lo[0]..hi[0], y lo[1]..hi[1]: frame and cross bars."""
    (x0, y0, z), (x1, y1) = lo, hi
    r = 0.0025
    corners = [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]
    bars = [shapes.cylinder_between(a, b, r, 8) for a, b in zip(corners, corners[1:] + corners[:1])]
    for y in np.linspace(y0, y1, cross_bars + 2)[1:-1]:
        bars.append(shapes.cylinder_between((x0, y, z), (x1, y, z), 0.7 * r, 6))
    return bars


def drawer(instance_id: int) -> ObjectModel:
    """A tabletop cabinet of panels with three stacked drawers (top to bottom), each an open box.

    Joints `top_slide`, `middle_slide`, `bottom_slide`: axis +x through each drawer's centre; a
    positive state pulls the drawer out (0 closed). Drawers are at least 19.5 cm deep, so at the
    0.16 m limit 3.5 cm or more stay inside.
    """
    rng = make_rng("drawer", instance_id)
    width = rng.uniform(0.28, 0.40)
    height = rng.uniform(0.30, 0.45)
    depth = rng.uniform(0.24, 0.32)
    panel = rng.uniform(0.008, 0.015)
    base_style = ("plinth", "feet", "none")[int(rng.integers(3))]
    base_h = 0.0 if base_style == "none" else rng.uniform(0.012, 0.03)
    top_over = rng.uniform(0.003, 0.01) if rng.random() < 0.5 else 0.0
    hx, hy = depth / 2, width / 2

    cabinet = [
        shapes.box_between((-hx, -hy, base_h), (hx, hy, base_h + panel)),
        shapes.box_between((-hx, -hy - top_over, height - panel), (hx + top_over, hy + top_over, height)),
        shapes.box_between((-hx, hy - panel, base_h), (hx, hy, height - panel)),
        shapes.box_between((-hx, -hy, base_h), (hx, -hy + panel, height - panel)),
        shapes.box_between((-hx, -hy, base_h), (-hx + panel, hy, height - panel)),
    ]
    if base_style == "plinth":
        cabinet.append(shapes.box_between((-hx + 0.01, -hy + 0.01, 0.0), (hx - 0.02, hy - 0.01, base_h + 0.001)))
    elif base_style == "feet":
        foot_r = rng.uniform(0.008, 0.015)
        for sx in (-1, 1):
            for sy in (-1, 1):
                cabinet.append(shapes.frustum(foot_r, foot_r, 0.0, base_h + 0.001, 12, xy=(sx * (hx - 0.03), sy * (hy - 0.03))))

    # Slot heights top to bottom: equal, or graduated with the deepest drawer at the bottom.
    ratio = 1.0 if rng.random() < 0.4 else rng.uniform(1.1, 1.5)
    weights = np.array([1.0, np.sqrt(ratio), ratio])
    free = (height - panel) - (base_h + panel) - 2 * panel
    slot_h = free * weights / weights.sum()
    front_t = rng.uniform(0.012, 0.02)
    box_depth = depth - panel - front_t - 0.01
    wall = rng.uniform(0.005, 0.009)
    handle_kind = ("bar", "knob")[int(rng.integers(2))]
    bar_len = min(rng.uniform(0.08, 0.16), 0.6 * width)
    bar_r = rng.uniform(0.005, 0.0075)
    standoff = bar_r + rng.uniform(0.018, 0.024)
    square = rng.random() < 0.4
    knob_head, knob_stem = rng.uniform(0.012, 0.018), rng.uniform(0.015, 0.025)
    handle_level = rng.uniform(0.5, 0.65)  # handle height within each drawer front, from its bottom

    drawers, origins, handles = [], [], []
    for k, h in enumerate(slot_h):
        s1 = (height - panel) - slot_h[:k].sum() - k * panel  # slot top; the slots above and dividers
        s0 = s1 - h
        if k > 0:  # divider shelf between this slot and the one above
            cabinet.append(shapes.box_between((-hx + panel, -hy + panel, s1), (hx, hy - panel, s1 + panel)))
        y_in = hy - panel - GAP
        xb = hx - front_t - box_depth
        wall_h = (h - 2 * GAP) * rng.uniform(0.6, 0.85)
        zb = s0 + GAP
        pieces = [
            shapes.box_between((hx - front_t, -y_in, zb), (hx, y_in, s1 - GAP)),
            shapes.box_between((xb, -y_in, zb), (hx - front_t, y_in, zb + wall)),
            shapes.box_between((xb, y_in - wall, zb), (hx - front_t, y_in, zb + wall_h)),
            shapes.box_between((xb, -y_in, zb), (hx - front_t, -y_in + wall, zb + wall_h)),
            shapes.box_between((xb, -y_in, zb), (xb + wall, y_in, zb + wall_h)),
        ]
        z_handle = zb + handle_level * (s1 - GAP - zb)
        if handle_kind == "bar":
            center = np.array([hx + standoff, 0.0, z_handle])
            pieces += shapes.bar_handle(center, bar_len, "y", "+x", standoff, bar_r, bar_r * 0.8, square)
        else:
            pieces += shapes.knob((hx - 0.001, 0.0, z_handle), "+x", 0.005, knob_stem, knob_head, 0.01)
            center = np.array([hx - 0.001 + knob_stem + 0.0045, 0.0, z_handle])  # middle of the head
        drawers.append(pieces)
        origins.append(shapes.bounds(pieces).mean(axis=0))  # a prismatic joint's origin: the drawer's centre
        handles.append(center)

    cab_color = random_color(rng, [(0.6, 0.45, 0.3), (0.9, 0.9, 0.88), (0.3, 0.32, 0.35), (0.45, 0.3, 0.2)])
    front_color = random_color(rng, [(0.7, 0.55, 0.38), (0.95, 0.95, 0.93), (0.4, 0.5, 0.6)])
    parts = (Part(tuple(cabinet), cab_color, PANEL_DENSITY),) + tuple(Part(tuple(d), front_color, PANEL_DENSITY) for d in drawers)
    feats = {F.HANDLE: Feature(handles, (1, 2, 3))}
    return ObjectModel(parts, joint_axes=[[1.0, 0.0, 0.0]] * 3, joint_origins=origins, features=feats).centered()
