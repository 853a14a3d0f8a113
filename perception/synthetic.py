"""Synthetic dataset-format samples (boxes and mug-like cylinders seen from one side by a camera
looking down at a table, with known poses; no simulator needed), for the tests and the speed benchmark."""
from __future__ import annotations

from typing import Any

import numpy as np

from sim.geometry import euler_to_matrix, invert_transform, joint_transform, look_at, make_transform, transform_points


def _box_surface(ext: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on an axis-aligned box centred at 0."""
    areas = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]]).repeat(2)
    face = rng.choice(6, n, p=areas / areas.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p = (rng.random((n, 3)) - 0.5) * ext
    p[np.arange(n), axis] = sign * ext[axis] / 2
    nrm = np.zeros((n, 3))
    nrm[np.arange(n), axis] = sign
    return p, nrm


def _cylinder_surface(radius: float, height: float, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Side and top of a z-axis cylinder centred at 0 (open bottom: it stands on the table)."""
    side = 2 * np.pi * radius * height
    top = np.pi * radius**2
    on_side = rng.random(n) < side / (side + top)
    th = rng.random(n) * 2 * np.pi
    z = (rng.random(n) - 0.5) * height
    r = np.sqrt(rng.random(n)) * radius
    p = np.where(on_side[:, None], np.stack([radius * np.cos(th), radius * np.sin(th), z], -1),
                 np.stack([r * np.cos(th), r * np.sin(th), np.full(n, height / 2)], -1))
    nrm = np.where(on_side[:, None], np.stack([np.cos(th), np.sin(th), np.zeros(n)], -1), np.array([0.0, 0.0, 1.0]))
    return p, nrm


def make_sample(rng: np.random.Generator, category: str = "mug", num_points: int = 1024, tilt_deg: float = 0.0) -> dict[str, Any]:
    """One sample in the dataset format (the keys of DESIGN.md plus T_world_cam)."""
    handle = None
    if category == "box":
        ext = rng.uniform([0.06, 0.04, 0.03], [0.16, 0.10, 0.10])
        p, nrm = _box_surface(ext, 6000, rng)
    else:
        radius, height = rng.uniform(0.03, 0.05), rng.uniform(0.07, 0.12)
        p, nrm = _cylinder_surface(radius, height, 6000, rng)
        if category == "mug":
            hext = np.array([0.02, 0.01, height * 0.6])
            hp, hn = _box_surface(hext, 1500, rng)
            hp[:, 0] += radius + hext[0] / 2
            handle = len(p)
            p, nrm = np.concatenate([p, hp]), np.concatenate([nrm, hn])
        ext = np.array([2 * radius + (0.02 if category == "mug" else 0.0), 2 * radius, height])
        if category == "mug":  # canonical origin at the box centre: shift the points
            p[:, 0] -= 0.01
    yaw = rng.uniform(-np.pi, np.pi)
    tilt = np.radians(tilt_deg) * rng.uniform(-1, 1, 2)
    R_wo = euler_to_matrix(np.array([tilt[0], tilt[1], yaw]))
    T_wo = make_transform(R_wo, np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), ext[2] / 2]))
    el, az, dist = rng.uniform(np.radians(20), np.radians(60)), rng.uniform(-np.pi, np.pi), rng.uniform(0.4, 0.7)
    target = np.array([0.0, 0.0, 0.05])
    eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    T_wc = look_at(eye, target)
    T_co = invert_transform(T_wc) @ T_wo
    pc = transform_points(T_co, p)
    nc = nrm @ T_co[:3, :3].T
    visible = (nc * pc).sum(-1) < 0
    idx = np.flatnonzero(visible)
    handle_visible = True if handle is None else bool(np.count_nonzero(idx >= handle) > 20)
    pick = rng.choice(idx, num_points, replace=len(idx) < num_points)
    pts = pc[pick] + rng.normal(0, 0.001, (num_points, 3))
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    return {
        "points": pts.astype(np.float32), "part_labels": np.zeros(num_points, np.int8),
        "T_cam_part": T_co[None], "part_extents": ext[None].astype(np.float32),
        "joint_type": np.zeros((0,), dtype="<U9"), "joint_axis": np.zeros((0, 3)), "joint_origin": np.zeros((0, 3)),
        "joint_state": np.zeros((0,)), "category": category, "instance_id": int(rng.integers(1 << 30)),
        "handle_visible": handle_visible, "intrinsics": K, "T_world_cam": T_wc, "T_cam_obj": T_co,
        "extents": ext.astype(np.float32), "num_visible": int(len(idx)),
    }


def make_samples(n: int, seed: int = 0, category: str = "mug", num_points: int = 1024, tilt_deg: float = 0.0) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    return [make_sample(rng, category, num_points, tilt_deg) for _ in range(n)]


def make_laptop_sample(rng: np.random.Generator, num_points: int = 512) -> dict[str, Any]:
    """A laptop-like two-box sample (base and lid hinged about -y at the base's back top edge) in the
    dataset format, posed by `sim.geometry.joint_transform` (the pybullet comparison lives in
    test_joints.py). Points cover both boxes' surfaces (no visibility culling)."""
    depth, width = rng.uniform(0.2, 0.25), rng.uniform(0.28, 0.34)
    base_t, lid_t = rng.uniform(0.012, 0.02), rng.uniform(0.005, 0.009)
    H = base_t + lid_t
    ext = np.array([[depth, width, base_t], [depth, width, lid_t]])
    c = np.array([[0.0, 0.0, -H / 2 + base_t / 2], [0.0, 0.0, H / 2 - lid_t / 2]])
    axis, q = np.array([0.0, -1.0, 0.0]), np.array([-depth / 2, 0.0, -H / 2 + base_t])
    state = rng.uniform(0.0, 2.0)
    M = joint_transform("revolute", axis, q, state)
    T_obj_part = np.stack([make_transform(np.eye(3), c[0]), M @ make_transform(np.eye(3), c[1])])
    n0 = num_points // 2
    p0, _ = _box_surface(ext[0], n0, rng)
    p1, _ = _box_surface(ext[1], num_points - n0, rng)
    p = np.concatenate([transform_points(T_obj_part[0], p0), transform_points(T_obj_part[1], p1)])
    labels = np.concatenate([np.zeros(n0, np.int8), np.ones(num_points - n0, np.int8)])
    yaw = rng.uniform(-np.pi, np.pi)
    T_wo = make_transform(euler_to_matrix(np.array([0.0, 0.0, yaw])), np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), H / 2]))
    el, az, dist = rng.uniform(np.radians(30), np.radians(60)), rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 0.8)
    T_wc = look_at(np.array([0.0, 0.0, 0.05]) + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]),
                   np.array([0.0, 0.0, 0.05]))
    T_co = invert_transform(T_wc) @ T_wo
    pts = transform_points(T_co, p) + rng.normal(0, 0.001, p.shape)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    return {
        "points": pts.astype(np.float32), "part_labels": labels, "T_cam_part": T_co @ T_obj_part,
        "part_extents": ext.astype(np.float32), "joint_type": np.array(["revolute"], dtype="<U9"),
        "joint_axis": (T_co[:3, :3] @ axis)[None], "joint_origin": transform_points(T_co, q[None]),
        "joint_state": np.array([state]), "category": "laptop", "instance_id": int(rng.integers(1 << 30)),
        "handle_visible": True, "intrinsics": K, "T_world_cam": T_wc, "T_cam_obj": T_co,
        "extents": np.array([depth, width, H], np.float32), "num_visible": num_points,
    }


def make_laptop_samples(n: int, seed: int = 0, num_points: int = 512) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    return [make_laptop_sample(rng, num_points) for _ in range(n)]
