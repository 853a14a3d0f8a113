"""Pluggable pose estimators for the episode loop, all returning `perception`'s `PoseEstimate`.

An `Estimator` is anything with `estimate(observation) -> PoseEstimate` (camera frame, batch of
one). `OracleEstimator` reads the simulator's ground truth carried by the observation;
`CheckpointEstimator` adapts a trained Flow6D or regression model, and `TrackingEstimator` a Flow6D
one that re-estimates each view of one object from the view before. The planner works from
`ObjectEstimate`, the same estimate moved to the world frame (`to_world`).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from assets import CHECKPOINT_DIR
from grasping.observation import Observation
from grasping.scene import ObjectEstimate
from perception.estimator import PoseEstimate
from perception.tracking import ObjectTracker, TrackingConfig
from sim.categories import get_category
from sim.geometry import axis_angle_to_matrix, invert_transform, transform_points

ESTIMATORS: tuple[str, ...] = ("oracle", "flow6d", "regression")
# The shipped checkpoints, wherever the package is installed (not relative to the working directory).
DEFAULT_CHECKPOINT_DIR = CHECKPOINT_DIR


class EstimatorError(RuntimeError):
    """The estimator could not produce a usable estimate for this observation."""


class HiddenObjectError(EstimatorError):
    """Too few of the object's points are visible (e.g. the hand hides it from the camera)."""


@runtime_checkable
class Estimator(Protocol):
    """Turns an observation into per-part poses, sizes and joints in the camera frame."""

    name: str

    def estimate(self, observation: Observation) -> PoseEstimate:
        ...


def _pose_estimate(T_cam_part: np.ndarray, extents: np.ndarray, joint_type: tuple[str, ...],
                   joint_axis: np.ndarray, joint_origin: np.ndarray, joint_state: np.ndarray,
                   timings_ms: dict[str, float]) -> PoseEstimate:
    """A batch-of-one `PoseEstimate` from camera-frame arrays (no diagnostics: not a model's output)."""
    T = np.asarray(T_cam_part, dtype=np.float64)
    J = len(joint_type)
    return PoseEstimate(
        R=T[None, :, :3, :3].copy(), t=T[None, :, :3, 3].copy(), extents=np.asarray(extents, np.float64)[None],
        joint_type=tuple(joint_type),
        joint_axis=np.asarray(joint_axis, np.float64).reshape(1, J, 3),
        joint_origin=np.asarray(joint_origin, np.float64).reshape(1, J, 3),
        joint_state=np.asarray(joint_state, np.float64).reshape(1, J),
        timings_ms=timings_ms,
    )


class OracleEstimator:
    """Ground-truth poses, sizes and joints (from `observation.truth`), optionally perturbed.

    Args:
        rot_noise_deg, trans_noise: std of a random rotation (about a random axis) and
            translation (metres) applied to the whole object, to probe the loop's tolerance.
        rng: draws the perturbation (required when any noise is set).
    """

    name = "oracle"

    def __init__(self, rot_noise_deg: float = 0.0, trans_noise: float = 0.0, rng: np.random.Generator | None = None):
        if (rot_noise_deg > 0 or trans_noise > 0) and rng is None:
            raise ValueError("a noisy oracle needs an rng.")
        self.rot_noise_deg = float(rot_noise_deg)
        self.trans_noise = float(trans_noise)
        self.rng = rng

    def estimate(self, observation: Observation) -> PoseEstimate:
        t0 = time.perf_counter()
        truth = observation.truth
        if truth is None:
            raise EstimatorError("the oracle needs the simulator's ground truth in the observation")
        T_cam_world = invert_transform(observation.T_world_cam)
        T_world_part = truth.T_world_part
        axis, origin = truth.joint_axis, truth.joint_origin
        if self.rot_noise_deg > 0 or self.trans_noise > 0:
            # One rigid error of the whole object about its root's centre, as a pose estimator makes.
            a = self.rng.standard_normal(3)
            R = axis_angle_to_matrix(a / np.linalg.norm(a), np.radians(self.rng.normal(0, self.rot_noise_deg)))
            c = T_world_part[0, :3, 3]
            E = np.eye(4)
            E[:3, :3] = R
            E[:3, 3] = c - R @ c + self.rng.normal(0, self.trans_noise, 3)
            T_world_part = E @ T_world_part
            axis = axis @ R.T
            origin = transform_points(E, origin)
        return _pose_estimate(
            T_cam_world @ T_world_part, truth.extents, truth.joint_type,
            axis @ T_cam_world[:3, :3].T, transform_points(T_cam_world, origin), truth.joint_state,
            {"total": (time.perf_counter() - t0) * 1e3},
        )


class CheckpointEstimator:
    """A trained `perception` model (Flow6D or the regression baseline) behind the Estimator protocol.

    Args:
        model: a `perception.estimator.Flow6DEstimator`.
        name: "flow6d" or "regression", for logs.
        min_points: observations with fewer object points are refused (EstimatorError).
        trace: also return the model's internals (DFM bin distributions per step, CFM residual
            trajectory) for visual debugging; costs a little time, so off unless recording.
        hypotheses: resampled runs pooled per estimate (None: the checkpoint's; see
            `Flow6DEstimator.estimate`).
    """

    def __init__(self, model, name: str, min_points: int = 64, trace: bool = False, hypotheses: int | None = None):
        self.model = model
        self.name = name
        self.min_points = int(min_points)
        self.trace = bool(trace)
        self.hypotheses = hypotheses

    def estimate(self, observation: Observation) -> PoseEstimate:
        self._check_visible(observation)
        try:
            return self.model.estimate(observation.points, T_world_cam=observation.T_world_cam,
                                       return_trace=self.trace, hypotheses=self.hypotheses)
        except ValueError as exc:
            raise EstimatorError(f"{self.name}: {exc}") from None

    def _check_visible(self, observation: Observation) -> None:
        if observation.num_points < self.min_points:
            raise HiddenObjectError(f"only {observation.num_points} object points visible (need {self.min_points})")


class TrackingEstimator(CheckpointEstimator):
    """A Flow6D checkpoint that tracks one object over consecutive views
    (`perception.tracking.ObjectTracker`): each view is refined from the estimate before it, and
    cold-started where there is none or the cloud disagrees with it (the object was moved or lifted).

    `reset()` forgets the object; an episode calls it before its first view. `tracked_views`
    counts the views since then that were tracked rather than cold-started. With `trace`, cold
    starts and tracked views carry their samplers' traces (a tracked view's are shorter: its
    3-step DFM and CFM; the late mode's none).

    Args:
        model: a `perception.estimator.Flow6DEstimator` with the two-stage sampler.
        config: how far a re-estimate trusts its prior.
        min_points, hypotheses, trace: as `CheckpointEstimator` (`hypotheses` for the cold starts).
    """

    def __init__(self, model, name: str = "flow6d", config: TrackingConfig = TrackingConfig(), min_points: int = 64,
                 hypotheses: int | None = None, trace: bool = False):
        if getattr(model, "sampler_steps", None) is None:
            raise ValueError(f"{name}: tracking needs a Flow6D checkpoint (its continuous stage); this one has none")
        super().__init__(model, name, min_points=min_points, trace=trace, hypotheses=hypotheses)
        self.tracker = ObjectTracker(model, config, hypotheses=hypotheses)
        self.tracked_views = 0

    def reset(self) -> None:
        self.tracker.reset()
        self.tracked_views = 0

    def estimate(self, observation: Observation) -> PoseEstimate:
        self._check_visible(observation)
        try:
            result = self.tracker.update(observation.points, observation.T_world_cam, return_trace=self.trace)
        except ValueError as exc:
            raise EstimatorError(f"{self.name}: {exc}") from None
        self.tracked_views += int(result.tracked[0])
        return result.estimate


def checkpoint_path(category: str, estimator: str, checkpoint_dir: str | Path | None = None) -> Path:
    """`<dir>/<category>.pt` (flow6d) or `<dir>/<category>-regression.pt` (regression)."""
    directory = Path(checkpoint_dir) if checkpoint_dir is not None else DEFAULT_CHECKPOINT_DIR
    return directory / (f"{category}.pt" if estimator == "flow6d" else f"{category}-regression.pt")


def make_estimator(name: str, category: str, checkpoint_dir: str | Path | None = None,
                   device: str = "cpu", seed: int = 0, trace: bool = False, hypotheses: int | None = None,
                   sampler_steps: tuple[int, int] | None = None, tracking: bool = False) -> Estimator:
    """The estimator called `name` for `category`; `sampler_steps` (DFM, CFM) applies to Flow6D
    checkpoints only (`Flow6DEstimator.set_sampler_steps`), and so does `tracking` (a
    `TrackingEstimator`): the oracle and the regression baseline estimate every view from
    scratch whatever it says.

    Raises:
        ValueError: unknown estimator or category, or a missing checkpoint
            ("no checkpoint at assets/checkpoints/<category>.pt").
    """
    get_category(category)
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; choose from: {', '.join(ESTIMATORS)}")
    if name == "oracle":
        return OracleEstimator()
    path = checkpoint_path(category, name, checkpoint_dir)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    from perception.estimator import Flow6DEstimator

    model = Flow6DEstimator.from_checkpoint(path, category=category, device=device, seed=seed)
    if sampler_steps is not None and model.sampler_steps is not None:
        model.set_sampler_steps(*sampler_steps)
    if tracking and name == "flow6d":
        return TrackingEstimator(model, name, hypotheses=hypotheses, trace=trace)
    return CheckpointEstimator(model, name, trace=trace, hypotheses=hypotheses)


# The planner's view ---------------------------------------------------------------------------


def to_world(estimate: PoseEstimate, T_world_cam: np.ndarray, index: int = 0) -> ObjectEstimate:
    """Move batch element `index` of a camera-frame estimate to the world frame; checks it is usable.

    Raises:
        EstimatorError: non-finite values or an articulated estimate without joints.
    """
    T_cam_part = estimate.T_cam_part[index]
    T_world_part = np.asarray(T_world_cam, dtype=np.float64) @ T_cam_part
    J = len(estimate.joint_type)
    axis = np.asarray(estimate.joint_axis[index], dtype=np.float64).reshape(J, 3) @ np.asarray(T_world_cam)[:3, :3].T
    norms = np.linalg.norm(axis, axis=1, keepdims=True)
    origin = transform_points(T_world_cam, np.asarray(estimate.joint_origin[index], dtype=np.float64).reshape(J, 3))
    out = ObjectEstimate(
        T_world_part=T_world_part, extents=np.asarray(estimate.extents[index], dtype=np.float64),
        joint_type=tuple(estimate.joint_type), joint_axis=axis / np.maximum(norms, 1e-12), joint_origin=origin,
        joint_state=np.asarray(estimate.joint_state[index], dtype=np.float64).reshape(J),
    )
    arrays = (out.T_world_part, out.extents, out.joint_axis, out.joint_origin, out.joint_state)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise EstimatorError("the estimate contains NaN or infinite values")
    if J and np.any(norms < 1e-9):
        raise EstimatorError("the estimate has a zero-length joint axis")
    return out


__all__ = [
    "ESTIMATORS", "Estimator", "EstimatorError", "HiddenObjectError", "OracleEstimator", "CheckpointEstimator", "TrackingEstimator",
    "ObjectEstimate",
    "make_estimator", "checkpoint_path", "to_world",
]
