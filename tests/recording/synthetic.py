"""Hand-built dataset samples (no simulator): a two-part, one-joint object seen by one camera."""
from __future__ import annotations

import numpy as np
from sim.geometry import axis_angle_to_matrix, invert_transform, look_at, make_transform, transform_points

WIDTH, HEIGHT = 64, 48  # small images keep the recordings tiny; the pinhole scales with them
INTRINSICS = np.array([[60.0, 0.0, WIDTH / 2], [0.0, 60.0, HEIGHT / 2], [0.0, 0.0, 1.0]])


def make_sample(rng: np.random.Generator, num_points: int = 300) -> dict:
    """A laptop-like sample: base box, lid box hinged about the world-y axis, camera 1 m away.

    Returns the dataset keys of DESIGN.md plus `T_world_cam`; points are drawn uniformly inside
    each part's box, so their labels are right by construction.
    """
    extents = np.array([[0.30, 0.20, 0.02], [0.30, 0.20, 0.01]])
    T_world_obj = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi)),
                                 np.array([0.5, 0.0, 0.75]))
    state = rng.uniform(0.2, 1.5)
    hinge = np.array([-0.15, 0.0, 0.01])  # back edge of the base, in the object frame
    R_lid = axis_angle_to_matrix(np.array([0.0, -1.0, 0.0]), state)
    T_obj_part = np.stack([
        make_transform(np.eye(3), np.zeros(3)),
        make_transform(R_lid, hinge + R_lid @ np.array([0.15, 0.0, 0.005])),
    ])
    T_world_cam = look_at(np.array([0.5 + rng.uniform(-0.2, 0.2), -0.8, 1.3]), T_world_obj[:3, 3])
    T_cam_world = invert_transform(T_world_cam)
    T_cam_part = T_cam_world @ T_world_obj @ T_obj_part

    labels = rng.integers(0, 2, num_points)
    local = (rng.random((num_points, 3)) - 0.5) * extents[labels]
    points = np.einsum("nij,nj->ni", T_cam_part[labels, :3, :3], local) + T_cam_part[labels, :3, 3]

    T_cam_obj = T_cam_world @ T_world_obj
    return {
        "points": points.astype(np.float32),
        "part_labels": labels.astype(np.int64),
        "T_cam_part": T_cam_part,
        "part_extents": extents,
        "joint_type": np.array(["revolute"]),
        "joint_axis": (T_cam_obj[:3, :3] @ np.array([0.0, -1.0, 0.0]))[None],
        "joint_origin": transform_points(T_cam_obj, hinge[None]),
        "joint_state": np.array([state]),
        "category": "laptop",
        "instance_id": 7,
        "handle_visible": False,
        "intrinsics": INTRINSICS.copy(),
        "T_world_cam": T_world_cam,
    }


def make_images(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A (H, W) depth image in metres with a dropout hole, and a (H, W) part segmentation."""
    depth = rng.uniform(0.8, 1.2, (HEIGHT, WIDTH)).astype(np.float32)
    depth[:4, :4] = np.nan
    seg = np.full((HEIGHT, WIDTH), -1, dtype=np.int32)
    seg[10:30, 10:40] = 0
    seg[30:40, 10:40] = 1
    return depth, seg
