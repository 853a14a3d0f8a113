"""What the estimator sees: the object's points cut from a rendered depth image by its mask
(the one observation pipeline, `sim.observe`, that the training data went through).

The simulator's segmentation stands in for the instance-mask network (Mask R-CNN in the paper):
only pixels of the object's body are lifted, so the robot's own pixels (an occluding arm) never
reach the estimator; they only hide part of the object. Ground truth rides along for the oracle.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasping.obstacles import ObstacleConfig, obstacle_points, thin_points
from grasping.scene import EpisodeScene, ObjectEstimate
from sim.geometry import transform_points
from sim.masks import MaskErrorConfig
from sim.noise import DepthNoiseConfig
from sim.observe import ObservationConfig, observe_object


@dataclass(frozen=True)
class Observation:
    """One camera frame of the object.

    Attributes:
        depth: (H, W) float32 metric z-depth (noisy, when noise is on, in the object's region of
            interest: the only pixels that become points), 0 invalid.
        intrinsics: (3, 3) camera matrix K.
        T_world_cam: (4, 4) camera pose (OpenCV camera frame).
        points: (N, 3) float64 object points in the camera frame (mask and valid depth).
        mask: (H, W) bool object pixels as the mask model gives them (before depth dropout).
        part_labels: (N,) part index per point, -1 for a point off the object (a mask error),
            when the segmentation knows parts (simulator).
        time: simulated seconds at which the frame was taken.
        obstacles: (M, 3) float64 world-frame points of everything else in view: not the object
            (as masked), the robot or the table (`grasping.obstacles`); what motions must miss.
        truth: simulator ground truth at `time` (world frame); only the oracle may read it.
    """

    depth: np.ndarray
    intrinsics: np.ndarray
    T_world_cam: np.ndarray
    points: np.ndarray
    mask: np.ndarray
    part_labels: np.ndarray | None = None
    time: float = 0.0
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    truth: ObjectEstimate | None = None

    @property
    def num_points(self) -> int:
        return int(len(self.points))

    def points_world(self) -> np.ndarray:
        """(N, 3) the object points in the world frame."""
        return transform_points(self.T_world_cam, self.points)


def observe(scene: EpisodeScene, rng: np.random.Generator, noise: DepthNoiseConfig | None = None,
            time: float = 0.0, mask_errors: MaskErrorConfig | None = None,
            obstacles: ObstacleConfig | None = None) -> Observation:
    """Render the scene's camera now and cut out the object through `sim.observe.observe_object`,
    the pipeline the training data went through.

    Args:
        scene: the episode scene.
        rng: draws the mask errors and the depth noise.
        noise: depth-noise model; None uses the dataset's default model (as the estimators saw
            in training); `DepthNoiseConfig(enabled=False)` gives clean depth.
        time: sim time stamp to store.
        mask_errors: the instance-mask error model; None: the exact mask.
        obstacles: how the rest of the frame becomes obstacle points; None: the defaults.
    """
    render = scene.render()
    config = ObservationConfig(noise=noise if noise is not None else DepthNoiseConfig(),
                               mask_errors=mask_errors if mask_errors is not None else MaskErrorConfig())
    obj = scene.world.object
    K = scene.camera.intrinsics.K
    view = observe_object(render, obj.body_id, obj.part_links, K, rng, config)
    T_world_cam = np.asarray(render.T_world_cam)
    ocfg = obstacles if obstacles is not None else ObstacleConfig()
    others = obstacle_points(view.depth, K, T_world_cam, view.mask, render.seg_body == scene.robot.uid, ocfg)
    if len(scene.prior_obstacles) and ocfg.enabled:
        others = thin_points(np.concatenate([others, scene.prior_obstacles]), ocfg.voxel)
    return Observation(
        depth=view.depth, intrinsics=K, T_world_cam=T_world_cam, points=view.points, mask=view.mask,
        part_labels=view.part_labels, time=float(time), obstacles=others, truth=scene.truth(),
    )


__all__ = ["Observation", "observe"]
