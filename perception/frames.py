"""The working frame in which poses are binned: the camera frame, or a gravity-aligned camera frame.

Gravity-aligned frame "g" (needs `T_world_cam`): origin at the camera, z = world up, x = the
camera's viewing direction projected on the horizontal plane (the camera heading), y = z cross x.
An object resting on a table then has roll = pitch = 0 (up to its tilt) and yaw = its heading
relative to the camera, whatever the camera's elevation: the rotation distribution collapses
from a 3-D spread to (mostly) one angle, and pitch stays far from gimbal lock.

Both frames share the camera origin, so a working-frame pose maps back with one rotation:
R_cam = R_cam_work @ R_work, t_cam = R_cam_work @ t_work.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

Frame = Literal["camera", "gravity"]
FRAMES: tuple[str, ...] = ("camera", "gravity")


def gravity_rotation(T_world_cam: np.ndarray) -> np.ndarray:
    """(..., 4, 4) camera extrinsics -> (..., 3, 3) R_work_cam of the gravity-aligned frame.

    Rows of the result are the gravity frame's axes written in camera coordinates. When the
    camera looks straight up or down its heading is undefined; the image's up direction (-y of
    the camera) stands in for it.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    R_wc = T[..., :3, :3]
    up = R_wc[..., 2, :]  # world z in camera coordinates: row 2 of R_world_cam
    fwd = np.broadcast_to(np.array([0.0, 0.0, 1.0]), up.shape)
    alt = np.broadcast_to(np.array([0.0, -1.0, 0.0]), up.shape)
    x = fwd - (fwd * up).sum(-1, keepdims=True) * up
    x_alt = alt - (alt * up).sum(-1, keepdims=True) * up
    degenerate = np.linalg.norm(x, axis=-1, keepdims=True) < 1e-3
    x = np.where(degenerate, x_alt, x)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(up, x)
    return np.stack([x, y, up], axis=-2)


def work_rotation(frame: str, T_world_cam: np.ndarray | None) -> np.ndarray:
    """R_work_cam (3, 3) (or batched) for the configured frame."""
    if frame == "camera":
        if T_world_cam is None:
            return np.eye(3)
        return np.broadcast_to(np.eye(3), np.asarray(T_world_cam).shape[:-2] + (3, 3)).copy()
    if frame == "gravity":
        if T_world_cam is None:
            raise ValueError("this model works in the gravity-aligned frame: pass T_world_cam (camera extrinsics).")
        return gravity_rotation(T_world_cam)
    raise ValueError(f"frame must be one of {FRAMES}. Got {frame!r}.")


def flip_reference(frame: str) -> np.ndarray:
    """Direction (working frame) that picks which end is up for an object that looks the same
    upside down: the member whose z axis leans toward it (`canonical_symmetric_rotation`).

    Halfway between up and the viewing direction: gravity frame (1, 0, 1) / sqrt(2), camera frame
    (0, -1, 1) / sqrt(2). Up alone would split lying objects, whose axis is horizontal, on the
    noise of their tilt; this direction decides them by the end facing away from the camera, and
    leaves undecided only an axis lying across the view, where both ends look alike anyway.
    """
    v = np.array([1.0, 0.0, 1.0]) if frame == "gravity" else np.array([0.0, -1.0, 1.0])
    return v / np.linalg.norm(v)


def symmetry_reference(frame: str) -> np.ndarray:
    """Direction (working frame) that fixes the free yaw of a symmetric object's target.

    The camera's viewing direction in both frames: +z of the camera frame, +x of the gravity
    frame (its horizontal projection). Any fixed direction works; this one keeps the canonical
    yaw at 0 in the gravity frame, so it lands on a bin centre.
    """
    return np.array([0.0, 0.0, 1.0]) if frame == "camera" else np.array([1.0, 0.0, 0.0])
