"""What the estimator sees: the object's points cut from a rendered depth image by its mask.

The simulator's segmentation stands in for the instance-mask network (Mask R-CNN in the paper):
only pixels of the object's body are lifted, so the robot's own pixels (an occluding arm) never
reach the estimator; they only hide part of the object. Ground truth rides along for the oracle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasping.scene import EpisodeScene, ObjectEstimate
from sim.camera import backproject
from sim.observe import part_segmentation
from sim.geometry import transform_points
from sim.noise import DepthNoiseConfig, apply_depth_noise


@dataclass(frozen=True)
class Observation:
    """One camera frame of the object.

    Attributes:
        depth: (H, W) float32 metric z-depth (noisy when noise is on), 0 invalid.
        intrinsics: (3, 3) camera matrix K.
        T_world_cam: (4, 4) camera pose (OpenCV camera frame).
        points: (N, 3) float64 object points in the camera frame (mask and valid depth).
        mask: (H, W) bool object pixels (before depth dropout).
        part_labels: (N,) part index per point, when the segmentation knows parts (simulator).
        time: simulated seconds at which the frame was taken.
        truth: simulator ground truth at `time` (world frame); only the oracle may read it.
    """

    depth: np.ndarray
    intrinsics: np.ndarray
    T_world_cam: np.ndarray
    points: np.ndarray
    mask: np.ndarray
    part_labels: np.ndarray | None = None
    time: float = 0.0
    truth: ObjectEstimate | None = None

    @property
    def num_points(self) -> int:
        return int(len(self.points))

    def points_world(self) -> np.ndarray:
        """(N, 3) the object points in the world frame."""
        return transform_points(self.T_world_cam, self.points)


def observe(scene: EpisodeScene, rng: np.random.Generator, noise: DepthNoiseConfig | None = None,
            time: float = 0.0) -> Observation:
    """Render the scene's camera now and cut out the object.

    Args:
        scene: the episode scene.
        rng: draws the depth noise.
        noise: depth-noise model; None uses the dataset's default model (as the estimators saw
            in training); `DepthNoiseConfig(enabled=False)` gives clean depth.
        time: sim time stamp to store.
    """
    render = scene.render()
    depth = apply_depth_noise(render.depth, noise if noise is not None else DepthNoiseConfig(), rng)
    body = scene.body_id
    mask = render.seg_body == body
    points, pixels = backproject(depth, scene.camera.intrinsics.K, mask)
    part_seg = part_segmentation(render, body, scene.world.object.part_links)
    labels = part_seg[pixels[:, 0], pixels[:, 1]].astype(np.int64) if len(pixels) else np.zeros(0, np.int64)
    return Observation(
        depth=depth, intrinsics=scene.camera.intrinsics.K, T_world_cam=np.asarray(render.T_world_cam),
        points=points, mask=mask, part_labels=labels, time=float(time), truth=scene.truth(),
    )


__all__ = ["Observation", "observe"]
