"""What the planner must keep clear of besides the table: the observed points of everything else.

From one depth frame, every `stride`-th pixel with valid depth becomes an obstacle point unless it is
- the target's: inside its instance mask (as the mask model gives it) grown by `mask_margin_px`,
  so that the target's own boundary, which an eroded mask loses, does not block its grasp;
- the robot's: a self-filter, as a real system filters its own body from the robot model and its
  joint states (the simulator's segmentation of the robot's body stands in for one);
- the table's: less than `table_margin` above the known table plane, or below it.

The rest (neighbours, whatever else is in view) is lifted to the world frame and thinned to one
point per `voxel` cube. Only perception enters: the depth, the estimator's mask and the robot's
own pixels; no object's ground-truth pose or shape does.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.camera import backproject
from sim.geometry import transform_points
from sim.masks import grow_mask
from sim.observe import mask_roi


@dataclass(frozen=True)
class ObstacleConfig:
    """Metres and pixels (640 x 480)."""

    enabled: bool = True
    mask_margin_px: int = 4  # the mask-error model erodes by up to 2 px (sim.masks), scaled for big masks
    table_z: float = 0.0  # the table plane (sim.world: its top at z = 0)
    table_margin: float = 0.01  # points this close above the table are the table's (depth noise, its edge)
    voxel: float = 0.008  # one point per cube this size
    stride: int = 2  # every stride-th pixel in each direction (3 mm apart at 1 m: finer than the voxel)

    def __post_init__(self) -> None:
        if self.mask_margin_px < 0 or self.voxel <= 0.0 or self.table_margin < 0.0 or self.stride < 1:
            raise ValueError(f"ObstacleConfig: mask_margin_px and table_margin must be >= 0, voxel > 0 and stride >= 1, got {self}")


def thin_points(points: np.ndarray, voxel: float) -> np.ndarray:
    """(N, 3) -> (M, 3): the first point of every occupied `voxel` cube, in input order."""
    if len(points) == 0:
        return np.zeros((0, 3))
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    _, first = np.unique((keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2], return_index=True)
    return points[np.sort(first)]


def obstacle_points(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, target_mask: np.ndarray,
                    robot_mask: np.ndarray | None, config: ObstacleConfig = ObstacleConfig()) -> np.ndarray:
    """The frame's obstacle points (module docstring).

    Args:
        depth: (H, W) metric z-depth, 0 invalid. K: (3, 3). T_world_cam: (4, 4).
        target_mask: (H, W) bool the target's instance mask.
        robot_mask: (H, W) bool the robot's own pixels, or None when it is not in view.

    Returns:
        (M, 3) float64 world-frame points.
    """
    if not config.enabled:
        return np.zeros((0, 3))
    keep = np.zeros(np.shape(depth), dtype=bool)
    keep[:: config.stride, :: config.stride] = True
    roi = mask_roi(target_mask, config.mask_margin_px)
    if roi is not None:  # the grown mask, computed on its bounding box only
        keep[roi] &= ~grow_mask(target_mask[roi], config.mask_margin_px)
    if robot_mask is not None:
        keep &= ~robot_mask
    points, _ = backproject(np.asarray(depth, dtype=np.float64), np.asarray(K, dtype=np.float64), keep)
    world = transform_points(np.asarray(T_world_cam, dtype=np.float64), points)
    world = world[world[:, 2] > config.table_z + config.table_margin]
    return thin_points(world, config.voxel)


__all__ = ["ObstacleConfig", "thin_points", "obstacle_points"]
