"""Generators of the rigid categories: bottle, bowl, can, mug, box.

Each generator is pure geometry: `(instance_id) -> ObjectModel`, all randomness from
`make_rng(category, instance_id)`. Graspable features stay within a Franka Panda's 8 cm stroke:
bottle and can bodies 4-7 cm across, mug bodies 6-9 cm with a handle a finger fits behind, bowls
12-20 cm across but grasped at a 3-6 mm rim, boxes with one side (along y) of 3-7 cm.
"""
from __future__ import annotations

import numpy as np

from sim.categories import features as F
from sim.categories import shapes
from sim.categories.model import Feature, ObjectModel, Part, random_color
from sim.seeding import make_rng

# Bulk densities (kg/m^3) of the solid pieces: a part-filled plastic bottle, a full drink can,
# glazed ceramic, a cardboard box with contents.
BOTTLE_DENSITY = 600.0
CAN_DENSITY = 1000.0
CERAMIC_DENSITY = 2300.0
BOX_DENSITY = 350.0


def bottle(instance_id: int) -> ObjectModel:
    """A solid of revolution: bevelled foot, body (straight or waisted), shoulder, neck and cap."""
    rng = make_rng("bottle", instance_id)
    radius = rng.uniform(0.02, 0.035)
    height = rng.uniform(0.15, 0.26)
    neck_r = max(0.009, radius * rng.uniform(0.35, 0.5))
    neck_h = rng.uniform(0.015, 0.04)
    cap_h = rng.uniform(0.01, 0.022)
    cap_r = neck_r + rng.uniform(0.001, 0.003)
    below_neck = height - neck_h - cap_h
    body_h = below_neck * rng.uniform(0.6, 0.78)
    shoulder_h = below_neck - body_h
    # Shoulder outline exponent: 1 is a cone, 2 a quarter ellipse, 3 almost square.
    shoulder_q = rng.uniform(1.0, 3.0)
    waist = rng.uniform(0.04, 0.12) if rng.random() < 0.4 else 0.0
    bevel = rng.uniform(0.003, 0.008)

    u = np.linspace(0.0, 1.0, 7)
    body_z = bevel + u * (body_h - bevel)
    body_r = radius * (1 - waist * np.sin(np.pi * u) ** 2)
    su = np.linspace(0.0, 1.0, 8)[1:]
    shoulder_z = body_h + su * shoulder_h
    shoulder_r = neck_r + (radius - neck_r) * (1 - su**shoulder_q) ** (1 / shoulder_q)
    profile = np.concatenate([
        [[radius - 0.8 * bevel, 0.0]],
        np.stack([body_r, body_z], axis=1),
        np.stack([shoulder_r, shoulder_z], axis=1),
        [[neck_r, below_neck + neck_h]],
    ])
    pieces = shapes.revolve_solid(profile, sections=24)
    pieces.append(shapes.frustum(cap_r, cap_r * 0.97, height - cap_h, height, sections=24))

    part = Part(tuple(pieces), random_color(rng, [(0.2, 0.5, 0.8), (0.2, 0.6, 0.3), (0.85, 0.85, 0.9), (0.6, 0.3, 0.1)]),
                BOTTLE_DENSITY)
    feats = {F.GRASP: Feature([[0.0, 0.0, body_h / 2]], (0,)), F.TOP: Feature([[0.0, 0.0, height]], (0,))}
    return ObjectModel((part,), features=feats).centered()


def can(instance_id: int) -> ObjectModel:
    """A drink or food can: bevelled foot, plain or ribbed body, necked-in top and a raised rim."""
    rng = make_rng("can", instance_id)
    radius = rng.uniform(0.02, 0.035)
    height = rng.uniform(max(0.07, 2.2 * radius), 0.16)
    bevel_h = rng.uniform(0.004, 0.012)
    bevel_r = radius * rng.uniform(0.8, 0.92)
    neck_h = rng.uniform(0.005, 0.015)
    top_r = radius * rng.uniform(0.85, 0.95)
    rim_w = rng.uniform(0.0012, 0.002)
    recess = rng.uniform(0.002, 0.004)
    ribs = int(rng.integers(3, 8)) if rng.random() < 0.35 else 0
    rib_depth = rng.uniform(0.005, 0.012) * radius

    body_top = height - neck_h
    z = np.linspace(bevel_h, body_top, 4 * ribs + 2 if ribs else 2)
    r = radius - rib_depth * np.sin(np.pi * ribs * (z - bevel_h) / (body_top - bevel_h)) ** 2 if ribs else np.full_like(z, radius)
    profile = np.concatenate([[[bevel_r, 0.0]], np.stack([r, z], axis=1), [[top_r, height - recess]]])
    pieces = shapes.revolve_solid(profile, sections=28)
    pieces += shapes.ring_sectors(top_r - rim_w, top_r, height - recess - 0.001, height, sections=20)

    part = Part(tuple(pieces), random_color(rng, [(0.8, 0.1, 0.1), (0.75, 0.75, 0.78), (0.1, 0.3, 0.7), (0.9, 0.7, 0.1)]),
                CAN_DENSITY)
    feats = {F.GRASP: Feature([[0.0, 0.0, height / 2]], (0,)), F.TOP: Feature([[0.0, 0.0, height - recess]], (0,))}
    return ObjectModel((part,), features=feats).centered()


def mug(instance_id: int) -> ObjectModel:
    """A (possibly tapered, bellied) cup of wall segments with a floor and a handle on +x."""
    rng = make_rng("mug", instance_id)
    belly = rng.uniform(0.0, 0.004) if rng.random() < 0.4 else 0.0
    r_max = 0.045 - belly  # the belly must not push the body past 9 cm across
    r_bottom = rng.uniform(0.03, r_max)
    r_top = float(np.clip(r_bottom * rng.uniform(0.92, 1.12), 0.03, r_max))
    height = rng.uniform(0.07, 0.12)
    wall = rng.uniform(0.003, 0.006)
    floor = rng.uniform(0.005, 0.01)
    sections = int(rng.integers(20, 29))

    def outer_r(zq: np.ndarray) -> np.ndarray:
        uq = np.asarray(zq) / height
        return r_bottom + (r_top - r_bottom) * uq + belly * np.sin(np.pi * uq)

    z = np.linspace(0.0, height, 4 if belly else 2)  # a straight wall needs a single ring of segments
    outer = np.stack([outer_r(z), z], axis=1)
    inner = outer - [wall, 0.0]  # a near-vertical wall: a horizontal offset is its thickness
    pieces = shapes.revolve_shell(outer, inner, sections)
    pieces.append(shapes.frustum(outer_r(0.0) - wall / 2, outer_r(floor) - wall / 2, 0.0, floor, sections))

    # Handle: a superellipse arc in the xz plane from the wall out to +x and back.
    section_r = rng.uniform(0.004, 0.0065)  # in the arc's plane
    section_w = section_r * rng.uniform(1.0, 1.6)  # across it (flat handles are wider)
    clearance = rng.uniform(0.02, 0.03)  # finger room between wall and handle
    reach = clearance + section_r
    z_top = height - rng.uniform(0.012, 0.025)
    # Long handles run most of the height, short "ear" handles hang from the top; either way the
    # outer bar stays at least 3.5 cm long, room for the fingers' 2 cm pads.
    z_bot = rng.uniform(0.012, 0.03) if rng.random() < 0.6 else z_top - rng.uniform(0.035, 0.05)
    z_bot = float(np.clip(z_bot, 0.008, z_top - 0.035))
    z_mid, half = (z_top + z_bot) / 2, (z_top - z_bot) / 2
    n = rng.uniform(2.0, 5.0)
    s = np.linspace(-np.pi / 2, np.pi / 2, 14)
    hz = z_mid + half * np.sign(np.sin(s)) * np.abs(np.sin(s)) ** (2 / n)
    hx = outer_r(hz) - wall / 2 + reach * np.abs(np.cos(s)) ** (2 / n)
    path = np.stack([hx, np.zeros_like(hx), hz], axis=1)
    handle = shapes.tube(path, section_w, sides=10, hint=np.array([0.0, 1.0, 0.0]), radius_b=section_r)
    pieces += handle

    part = Part(tuple(pieces), random_color(rng, [(0.95, 0.95, 0.92), (0.2, 0.3, 0.6), (0.7, 0.2, 0.2), (0.3, 0.3, 0.3)]),
                CERAMIC_DENSITY)
    hv = np.concatenate([h.vertices for h in handle])
    box_min, box_max = hv.min(axis=0), hv.max(axis=0)
    # Start the handle box just outside the wall so wall points never count as handle points.
    box_min[0] = float(outer_r(np.linspace(0, height, 9)).max()) + 0.002
    feats = {
        F.HANDLE: Feature([[outer_r(z_mid) - wall / 2 + reach, 0.0, z_mid]], (0,)),
        F.RIM: Feature([[-(r_top - wall / 2), 0.0, height]], (0,)),
        F.HANDLE_BOX_MIN: Feature([box_min], (0,)),
        F.HANDLE_BOX_MAX: Feature([box_max], (0,)),
    }
    return ObjectModel((part,), features=feats).centered()


def bowl(instance_id: int) -> ObjectModel:
    """A thin curved wall of revolution on a floor disc, optionally on a foot ring and with a rolled lip."""
    rng = make_rng("bowl", instance_id)
    radius = rng.uniform(0.06, 0.097)  # outer rim radius; a rolled lip adds up to 3 mm
    height = rng.uniform(0.05, min(0.09, 0.9 * radius))
    r_floor = radius * rng.uniform(0.35, 0.6)
    wall = rng.uniform(0.003, 0.006)
    # Wall outline exponent: 1 is a cone, 2 a quarter ellipse (round bowl), 3 flat-bottomed.
    n = rng.uniform(1.0, 3.0)
    foot_h = rng.uniform(0.004, 0.008) if rng.random() < 0.5 else 0.0
    lip = rng.random() < 0.35
    sections = int(rng.integers(20, 29))

    theta = np.linspace(0.0, np.pi / 2, 5)
    r = r_floor + (radius - r_floor) * np.sin(theta) ** (2 / n)
    z = foot_h + (height - foot_h) * (1 - np.cos(theta) ** (2 / n))
    outer = np.stack([r, z], axis=1)
    inner = shapes.offset_profile(outer, wall)
    inner[-1] = [radius - wall, height]  # a level rim, whatever the wall's slope
    pieces = shapes.revolve_shell(outer, inner, sections)
    pieces.append(shapes.frustum(r_floor, r_floor, foot_h, foot_h + wall, sections))
    if foot_h > 0:
        foot_r = r_floor * rng.uniform(0.7, 0.9)
        pieces += shapes.ring_sectors(foot_r - rng.uniform(0.003, 0.006), foot_r, 0.0, foot_h + 0.001, sections)
    rim_r = radius - wall / 2
    if lip:
        a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
        circle = np.stack([rim_r * np.cos(a), rim_r * np.sin(a), np.full_like(a, height)], axis=1)
        pieces += shapes.tube(circle, wall * rng.uniform(0.7, 1.0), sides=8, hint=np.array([0.0, 0.0, 1.0]), closed=True)

    part = Part(tuple(pieces), random_color(rng, [(0.95, 0.95, 0.95), (0.8, 0.6, 0.4), (0.3, 0.5, 0.7), (0.5, 0.7, 0.5)]),
                CERAMIC_DENSITY)
    rim = [[rim_r, 0.0, height], [0.0, rim_r, height], [-rim_r, 0.0, height], [0.0, -rim_r, height]]
    return ObjectModel((part,), features={F.RIM: Feature(rim, (0, 0, 0, 0))}).centered()


def box(instance_id: int) -> ObjectModel:
    """A packaging box: plain, rounded, chamfered or with a lid; its narrow side (3-7 cm) is along y."""
    rng = make_rng("box", instance_id)
    style = ("plain", "rounded", "chamfered", "lidded")[int(rng.integers(4))]
    narrow = rng.uniform(0.03, 0.066 if style == "lidded" else 0.07)
    # At least 2 cm longer than wide: the footprint has a clear long axis, so a box looks the same
    # only under a half turn about z (the 2-fold symmetry its category declares), not a quarter turn.
    length = rng.uniform(max(0.05, narrow + 0.02), 0.22)
    height = rng.uniform(0.04, 0.22)

    if style == "plain":
        pieces = [shapes.box((length, narrow, height), (0.0, 0.0, height / 2))]
    elif style == "rounded":
        outline = shapes.rounded_rectangle(length, narrow, narrow * rng.uniform(0.15, 0.45))
        pieces = [shapes.extrude(outline, 0.0, height, "z")]
    elif style == "chamfered":
        c = narrow * rng.uniform(0.1, 0.25)
        hx, hy = length / 2, narrow / 2
        outline = np.array([[hx, hy - c], [hx - c, hy], [-hx + c, hy], [-hx, hy - c],
                            [-hx, -hy + c], [-hx + c, -hy], [hx - c, -hy], [hx, -hy + c]])
        pieces = [shapes.extrude(outline, 0.0, height, "z")]
    else:
        lid_h = min(rng.uniform(0.015, 0.03), height / 3)
        over = rng.uniform(0.001, 0.002)
        pieces = [
            shapes.box((length, narrow, height - lid_h + 0.001), (0.0, 0.0, (height - lid_h + 0.001) / 2)),
            shapes.box((length + 2 * over, narrow + 2 * over, lid_h), (0.0, 0.0, height - lid_h / 2)),
        ]

    part = Part(tuple(pieces), random_color(rng, [(0.8, 0.7, 0.5), (0.9, 0.9, 0.85), (0.7, 0.2, 0.3), (0.2, 0.4, 0.6)]),
                BOX_DENSITY)
    return ObjectModel((part,), features={F.GRASP: Feature([[0.0, 0.0, height / 2]], (0,))}).centered()
