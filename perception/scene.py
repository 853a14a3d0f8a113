"""All the objects of a view in one call: several categories, one batch per checkpoint.

    scene = SceneEstimator.from_checkpoints("assets/checkpoints", ["mug", "can", "laptop"])
    poses = scene.estimate(["mug", "can", "mug"], [p0, p1, p2], T_world_cam=T)
    poses[2].T_cam_part[0, 0]         # the second mug's root part, (4, 4)
"""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from perception.estimator import Flow6DEstimator, PoseEstimate


class SceneEstimator:
    """One estimator per category; `estimate` groups a view's objects by category, runs each
    group as one batch and returns the estimates in input order.

    An object's estimate equals row j of `estimator.estimate(group)` where the group holds that
    category's clouds in input order and j is the object's place among them (same seed, same
    hypotheses). With one object of a category in the view that is exactly the per-object call;
    with several, the group shares one RNG stream, as any batched call does.
    """

    def __init__(self, estimators: Mapping[str, Flow6DEstimator]):
        for category, est in estimators.items():
            if est.category != category:
                raise ValueError(f"the estimator for {category!r} is a {est.category} model.")
        self.estimators = dict(estimators)

    @classmethod
    def from_checkpoints(cls, folder: str | os.PathLike, categories: Sequence[str], regression: bool = False,
                         device: str = "cpu", seed: int = 0) -> "SceneEstimator":
        """`folder/<category>.pt` (or `<category>-regression.pt`) for each category."""
        suffix = "-regression" if regression else ""
        return cls({c: Flow6DEstimator.from_checkpoint(Path(folder) / f"{c}{suffix}.pt", category=c, device=device,
                                                       seed=seed) for c in categories})

    def estimate(self, categories: Sequence[str], points: Sequence[np.ndarray], T_world_cam: np.ndarray | None = None,
                 seed: int | None = None, hypotheses: int | None = None, **kwargs) -> list[PoseEstimate]:
        """Estimate every object of a view.

        Args:
            categories: M category names, one per object.
            points: M clouds (N_i, 3), camera frame, metres.
            T_world_cam: (4, 4) the view's camera pose, or (M, 4, 4) one per object.
            seed, hypotheses, kwargs: passed to each category's `Flow6DEstimator.estimate`.
        Returns:
            M estimates of batch size 1, in input order; `timings_ms` are those of the object's
            whole category batch.
        Raises:
            ValueError: lengths that differ, a category without an estimator, or what the
                estimator refuses.
        """
        M = len(categories)
        if len(points) != M:
            raise ValueError(f"got {M} categories and {len(points)} clouds.")
        if M == 0:
            return []
        missing = sorted(set(categories) - set(self.estimators))
        if missing:
            raise ValueError(f"no estimator for {missing}; this scene estimator has {sorted(self.estimators)}.")
        Tw = None if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64)
        if Tw is not None and Tw.shape not in ((4, 4), (M, 4, 4)):
            raise ValueError(f"T_world_cam must be (4, 4) or (M, 4, 4) with M = {M}. Got {Tw.shape}.")
        out: list[PoseEstimate | None] = [None] * M
        for category in dict.fromkeys(categories):  # first-appearance order
            rows = [i for i, c in enumerate(categories) if c == category]
            T = None if Tw is None else (Tw if Tw.ndim == 2 else Tw[rows])
            pose = self.estimators[category].estimate([points[i] for i in rows], T_world_cam=T, seed=seed,
                                                      hypotheses=hypotheses, **kwargs)
            for j, i in enumerate(rows):
                out[i] = row(pose, j)
        return out  # type: ignore[return-value]


def row(pose: PoseEstimate, j: int) -> PoseEstimate:
    """Cloud j of a batched estimate as an estimate of batch size 1."""
    one = slice(j, j + 1)
    return replace(pose, R=pose.R[one], t=pose.t[one], extents=pose.extents[one], joint_axis=pose.joint_axis[one],
                   joint_origin=pose.joint_origin[one], joint_state=pose.joint_state[one],
                   timings_ms=dict(pose.timings_ms),
                   diagnostics=None if pose.diagnostics is None else pose.diagnostics.rows(one))
