"""Tracking: re-estimate an object from its previous estimate, for consecutive views of it.

A robot re-observes the same object after every phase. Its previous estimate, held in the world
frame (a static object stays put while the camera moves), is moved into the new view and stands in
for the discrete stage, in one of two ways (`TrackingConfig.mode`):
- "anchor" (the default): the prior's bins are the stage-1 posterior, with probability 1, in the
  three angles (`prior_dims` "rotation"; the DFM still runs, shortened to `dfm_steps`, for the
  translation's bins) or in all six ("pose": no DFM), as the checkpoint says
  (`Flow6DConfig.tracking_prior_dims`) unless the config names one; the mixture draw, the
  continuous stage (`cfm_steps`) and the pooling of `hypotheses` resamplings run as in a cold start
  (`Flow6DEstimator.estimate_from_prior`). The continuous stage was trained from anchors a few
  bins off, so it corrects a prior within them instead of keeping it: a prior 1 deg off comes
  back as close as a cold start, and refinements in a row do not drift (docs/speed.md, "What a
  refinement does to a prior").
- "late": the continuous stage starts from the prior late in its flow (`start_step` of a grid
  of `flow_steps`), deterministically, with no mixture draw and one resampling
  (`Flow6DEstimator.refine`): the preprocessing, one canonical-cloud encoder pass and one
  velocity step. About half the anchor mode's time, but it keeps most of the prior's error and
  adds its own, so its errors drift over views.
The kept root pose is then a weighted mean of the prior and the refined pose (`prior_weight`;
every part and joint moves rigidly with the root): for an object that stays put, a running
average over its views.

A cold start (`Flow6DEstimator.estimate`) runs instead where there is no prior, or where the cloud
disagrees with it (the object was moved, knocked over, or the prior was wrong to begin with):
- fewer than `min_inside` of the cloud's points lie in the refined parts' boxes (the estimated
  extents grown by `box_margin_m`). The continuous stage only corrects what it was trained to,
  residuals of a few bins: the late mode moves a prior 5 cm off by millimetres, and the anchor
  mode's rotation stays in the prior's bins, so the size of a correction alone cannot tell a
  moved object;
- or the refinement moved the prior further than `max_rotation_deg` or `max_translation_m`;
- and, across views (`ObjectTracker`), when the cloud's median point moved more than
  `max_centre_shift_m` from where the previous view put it relative to the object: a moved
  object takes its points along, a prior does not.
Not in the paper, which estimates every frame from scratch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from perception.estimator import PRIOR_DIMS, EstimateDiagnostics, Flow6DEstimator, PoseEstimate
from perception.geometry import rotation_error
from sim.geometry import invert_transform, make_transform, matrix_to_quat, quat_to_matrix


@dataclass
class TrackingConfig:
    """How far a tracked re-estimate trusts its prior.

    Attributes:
        mode: "anchor" or "late" (the module's docstring).
        prior_dims, hypotheses, dfm_steps, cfm_steps: the anchor mode's: the dimensions the
            prior's bins stand in for the DFM's ("rotation", "pose", or None: the checkpoint's
            `tracking_prior_dims`), the pooled resamplings, and the two samplers' steps (their
            own, whatever steps the cold starts run).
        start_step, flow_steps: the late mode's: the prior enters the continuous flow at grid
            step `start_step` of `flow_steps` (9 of 10 leaves one step: the endpoint head's
            estimate from the prior).
        prior_weight: the prior's weight in the kept root pose (rotations by normalized
            quaternion interpolation); 0 keeps the refined pose as it is.
        min_inside, box_scale, box_margin_m: a refined pose whose parts' boxes, scaled by
            box_scale about their centres and grown by the margin, hold fewer than this fraction
            of the cloud is refused, and that cloud cold-started.
        max_rotation_deg, max_translation_m: so is a refined pose further than this from its
            prior (rotation under the category's symmetry).
        max_centre_shift_m: `ObjectTracker` cold-starts a view whose cloud median (world frame)
            lies further than this from the previous view's, carried with the object's pose. A
            push the hand half hides moves the visible median by less than it moves the object
            (1.9 cm for a 3.3 cm push in a `--disturb` episode), and a tracked view of a moved
            object barely moves its estimate. A still object's median stays put, so a tighter
            bound costs cold starts only where the hand or a moving part changes what is seen.
        test_points: the tests above look at every n-th of the cloud's points, in its order, with
            n = N // test_points: between test_points and twice as many points (all of them when
            N <= test_points). An episode's view of a cabinet holds about 100,000, and
            over all of them the box test and the median made a tracked view as slow as a cold
            start (docs/speed.md, "Tracking in episodes").
    """

    mode: str = "anchor"
    prior_dims: str | None = None
    hypotheses: int = 1
    dfm_steps: int = 3
    cfm_steps: int = 3
    start_step: int = 9
    flow_steps: int = 10
    prior_weight: float = 0.7
    min_inside: float = 0.8
    box_scale: float = 1.0
    box_margin_m: float = 0.01
    max_rotation_deg: float = 10.0
    max_translation_m: float = 0.02
    max_centre_shift_m: float = 0.01
    test_points: int = 4096

    def __post_init__(self) -> None:
        if self.mode not in ("anchor", "late"):
            raise ValueError(f"mode must be 'anchor' or 'late'. Got {self.mode!r}.")
        if self.prior_dims is not None and self.prior_dims not in PRIOR_DIMS:
            raise ValueError(f"prior_dims must be None or one of {sorted(PRIOR_DIMS)}. Got {self.prior_dims!r}.")
        if min(self.hypotheses, self.dfm_steps, self.cfm_steps, self.flow_steps) < 1:
            raise ValueError(f"hypotheses and step counts must be >= 1. Got hypotheses {self.hypotheses}, "
                             f"steps {self.dfm_steps}, {self.cfm_steps}, {self.flow_steps}.")
        if self.mode == "late" and not 0 <= self.start_step < self.flow_steps:
            raise ValueError(f"start_step must be in 0..flow_steps - 1. Got {self.start_step} of {self.flow_steps}.")
        if not self.max_centre_shift_m > 0:
            raise ValueError(f"max_centre_shift_m must be positive. Got {self.max_centre_shift_m}.")
        if not 0.0 <= self.min_inside <= 1.0 or self.box_margin_m < 0 or not self.box_scale > 0:
            raise ValueError(f"min_inside must be in [0, 1], box_scale > 0 and box_margin_m >= 0. Got {self.min_inside}, "
                             f"{self.box_scale}, {self.box_margin_m}.")
        if self.test_points < 1:
            raise ValueError(f"test_points must be >= 1. Got {self.test_points}.")
        if not 0.0 <= self.prior_weight < 1.0:
            raise ValueError(f"prior_weight must be in [0, 1). Got {self.prior_weight}.")
        if not self.max_rotation_deg > 0 or not self.max_translation_m > 0:
            raise ValueError(f"the refusal bounds must be positive. Got {self.max_rotation_deg} deg, "
                             f"{self.max_translation_m} m.")


@dataclass
class TrackedEstimate:
    """A batch's estimates and how each came about.

    Attributes:
        estimate: the PoseEstimate of all B clouds (camera frame), tracked and cold rows merged;
            its bins (`diagnostics.top_bins` etc.) are None when any row was tracked.
        tracked: (B,) True where the prior was refined and kept, False where the cloud was
            cold-started (no prior, or the refinement moved too far).
        correction_deg, correction_m: (B,) how far the refinement moved each prior (NaN without one).
        inside: (B,) the fraction of the cloud in the refined parts' boxes (NaN without a prior).
    """

    estimate: PoseEstimate
    tracked: np.ndarray
    correction_deg: np.ndarray
    correction_m: np.ndarray
    inside: np.ndarray


def track(estimator: Flow6DEstimator, points: np.ndarray | list[np.ndarray], T_world_cam: np.ndarray,
          T_world_prior: np.ndarray | None, config: TrackingConfig = TrackingConfig(),
          seed: int | None = None, hypotheses: int | None = None, return_trace: bool = False) -> TrackedEstimate:
    """Re-estimate B objects from their previous root poses.

    Args:
        points: (B, N, 3) or a list of (N_i, 3) camera-frame clouds, metres.
        T_world_cam: (4, 4) or (B, 4, 4) this view's extrinsics.
        T_world_prior: (B, 4, 4) each object's previous root-part pose in the world, NaN rows (or
            None for all) where there is none.
        seed: the resampling seed (default: the estimator's).
        hypotheses: the cold starts' pooled resamplings (default: the checkpoint's).
        return_trace: attach the samplers' traces, as `estimate` does: the cold starts' and the
            anchor mode's (its shortened DFM's own trajectory, whose angles the prior's bins then
            replace, and its CFM steps); the late mode has none. Kept where all B rows come from
            one call, as every single object's view does.
    """
    clouds = [np.asarray(p) for p in points]
    B = len(clouds)
    Tw = np.broadcast_to(np.asarray(T_world_cam, dtype=np.float64), (B, 4, 4))
    prior = np.full((B, 4, 4), np.nan) if T_world_prior is None else np.asarray(T_world_prior, dtype=np.float64)
    if prior.shape != (B, 4, 4):
        raise ValueError(f"T_world_prior must be (B, 4, 4) with B = {B}. Got {prior.shape}.")
    has_prior = np.isfinite(prior).all(axis=(1, 2))
    tracked = np.zeros(B, dtype=bool)
    rot = np.full(B, np.nan)
    trans = np.full(B, np.nan)
    inside = np.full(B, np.nan)
    rows: dict[int, tuple[PoseEstimate, int]] = {}
    idx = np.flatnonzero(has_prior)
    if len(idx):
        T_cam_prior = invert_transform(Tw[idx]) @ prior[idx]
        refined = refine(estimator, [clouds[i] for i in idx], Tw[idx], T_cam_prior, config, seed, return_trace)
        rot[idx] = np.degrees(rotation_error(torch.from_numpy(refined.R[:, 0]), torch.from_numpy(T_cam_prior[:, :3, :3]),
                                             estimator.symmetry).numpy())
        trans[idx] = np.linalg.norm(refined.t[:, 0] - T_cam_prior[:, :3, 3], axis=-1)
        inside[idx] = [inside_fraction(every_nth(clouds[i], config.test_points), refined, j, config.box_margin_m,
                                       config.box_scale) for j, i in enumerate(idx)]
        ok = ((inside[idx] >= config.min_inside) & (rot[idx] <= config.max_rotation_deg)
              & (trans[idx] <= config.max_translation_m))
        tracked[idx] = ok
        if config.prior_weight > 0:
            _pull_towards(refined, T_cam_prior, config.prior_weight)
        rows.update({int(i): (refined, j) for j, i in enumerate(idx) if ok[j]})
    cold = np.flatnonzero(~tracked)
    if len(cold):
        fresh = estimator.estimate([clouds[i] for i in cold], T_world_cam=Tw[cold], seed=seed, hypotheses=hypotheses,
                                   return_trace=return_trace)
        rows.update({int(i): (fresh, j) for j, i in enumerate(cold)})
    return TrackedEstimate(_merge(rows, B), tracked, rot, trans, inside)


def refine(estimator: Flow6DEstimator, clouds: list[np.ndarray], T_world_cam: np.ndarray, T_cam_prior: np.ndarray,
           config: TrackingConfig, seed: int | None, return_trace: bool = False) -> PoseEstimate:
    """The continuous stage from each cloud's prior (B, 4, 4), camera frame, as `config.mode` says
    (a trace in the anchor mode only)."""
    if config.mode == "anchor":
        dims = config.prior_dims if config.prior_dims is not None else estimator.tracking_prior_dims
        return estimator.estimate_from_prior(clouds, T_world_cam, T_cam_prior, seed=seed, hypotheses=config.hypotheses,
                                             dims=dims, dfm_steps=config.dfm_steps, steps=config.cfm_steps,
                                             return_trace=return_trace)
    return estimator.refine(clouds, T_world_cam, T_cam_prior, config.start_step, seed=seed, steps=config.flow_steps)


def every_nth(points: np.ndarray, limit: int) -> np.ndarray:
    """Every n-th row of (N, 3) `points` in their order, n = N // limit: from `limit` to fewer than
    2 * `limit` rows (all N when N <= limit)."""
    return points[:: max(1, len(points) // limit)]


def inside_fraction(points: np.ndarray, estimate: PoseEstimate, row: int, margin: float, scale: float = 1.0) -> float:
    """The fraction of a (N, 3) camera-frame cloud inside any of row `row`'s part boxes (each
    part's pose and extents, the extents times `scale`, grown by `margin` on every side)."""
    p = np.asarray(points, dtype=np.float64)
    inside = np.zeros(len(p), dtype=bool)
    for k in range(estimate.R.shape[1]):
        local = (p - estimate.t[row, k]) @ estimate.R[row, k]
        inside |= np.all(np.abs(local) <= estimate.extents[row, k] * scale / 2 + margin, axis=1)
    return float(inside.mean())


def _pull_towards(estimate: PoseEstimate, T_cam_prior: np.ndarray, weight: float) -> None:
    """Move each row's root pose (and rigidly with it every part and joint) to the weighted mean
    of the prior (B, 4, 4) and itself, in place."""
    T_root = estimate.T_cam_part[:, 0]
    B = len(T_root)
    q_prior, q_root = np.split(matrix_to_quat(np.concatenate([T_cam_prior[:, :3, :3], T_root[:, :3, :3]])), [B])
    q_root = np.where((np.sum(q_prior * q_root, -1) < 0)[:, None], -q_root, q_root)  # the same hemisphere
    q = weight * q_prior + (1 - weight) * q_root
    target = make_transform(quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True)),
                            weight * T_cam_prior[:, :3, 3] + (1 - weight) * T_root[:, :3, 3])
    C = target @ invert_transform(T_root)  # (B, 4, 4) the rigid correction
    estimate.R = C[:, None, :3, :3] @ estimate.R
    estimate.t = (C[:, None, :3, :3] @ estimate.t[..., None])[..., 0] + C[:, None, :3, 3]
    estimate.joint_axis = (C[:, None, :3, :3] @ estimate.joint_axis[..., None])[..., 0]
    estimate.joint_origin = (C[:, None, :3, :3] @ estimate.joint_origin[..., None])[..., 0] + C[:, None, :3, 3]


def _merge(rows: dict[int, tuple[PoseEstimate, int]], B: int) -> PoseEstimate:
    """Row b of the result is row rows[b][1] of estimate rows[b][0]; the bins are kept where every
    source has them (the late mode has none), a trace only where there is one source."""
    sources = [rows[b] for b in range(B)]
    first = sources[0][0]
    if all(est is first and j == b for b, (est, j) in enumerate(sources)) and len(first.R) == B:
        return first  # one estimate in order (every object tracked, or every one cold): nothing to gather
    keep_bins = all(est.diagnostics.top_bins is not None for est, _ in sources)

    def take(name: str) -> np.ndarray:
        return np.stack([getattr(est, name)[j] for est, j in sources])

    def take_diagnostic(name: str) -> np.ndarray:
        return np.stack([getattr(est.diagnostics, name)[j] for est, j in sources])

    def take_bins(name: str) -> np.ndarray | None:
        return take_diagnostic(name) if keep_bins and getattr(first.diagnostics, name) is not None else None

    timings: dict[str, float] = {}
    for est in {id(e): e for e, _ in sources}.values():
        for k, v in est.timings_ms.items():
            timings[k] = timings.get(k, 0.0) + v
    diagnostics = EstimateDiagnostics(frame=first.diagnostics.frame, R_work_cam=take_diagnostic("R_work_cam"),
                                      centroid=take_diagnostic("centroid"), top_bins=take_bins("top_bins"),
                                      top_probs=take_bins("top_probs"), anchor_bins=take_bins("anchor_bins"))
    return PoseEstimate(
        R=take("R"), t=take("t"), extents=take("extents"), joint_type=first.joint_type,
        joint_axis=take("joint_axis"), joint_origin=take("joint_origin"), joint_state=take("joint_state"),
        timings_ms=timings, hypotheses=max(est.hypotheses for est, _ in sources), diagnostics=diagnostics,
    )


class ObjectTracker:
    """One object over consecutive views: the first view is a cold start, each later one is
    tracked from the estimate before it (or cold-started where `track` refuses the prior).

        tracker = ObjectTracker(estimator)
        for points, T_world_cam in views:
            result = tracker.update(points, T_world_cam)   # result.tracked[0]: was it tracked?
    """

    def __init__(self, estimator: Flow6DEstimator, config: TrackingConfig = TrackingConfig(),
                 hypotheses: int | None = None):
        self.estimator, self.config, self.hypotheses = estimator, config, hypotheses
        self.T_world_obj: np.ndarray | None = None
        self.centre_offset: np.ndarray | None = None  # cloud median minus object origin, world frame

    def reset(self) -> None:
        """Forget the prior: the next view is a cold start."""
        self.T_world_obj = None
        self.centre_offset = None

    def update(self, points: np.ndarray, T_world_cam: np.ndarray, seed: int | None = None,
               return_trace: bool = False) -> TrackedEstimate:
        T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        sample = every_nth(np.asarray(points), self.config.test_points)
        centre = T_world_cam[:3, :3] @ np.median(sample.astype(np.float64), axis=0) + T_world_cam[:3, 3]
        prior = None
        if self.T_world_obj is not None and self.centre_offset is not None:
            expected = self.T_world_obj[:3, 3] + self.centre_offset
            if np.linalg.norm(centre - expected) <= self.config.max_centre_shift_m:
                prior = self.T_world_obj[None]
        result = track(self.estimator, [points], T_world_cam, prior, self.config, seed=seed, hypotheses=self.hypotheses,
                       return_trace=return_trace)
        self.T_world_obj = T_world_cam @ result.estimate.T_cam_part[0, 0]
        self.centre_offset = centre - self.T_world_obj[:3, 3]
        return result


__all__ = ["TrackingConfig", "TrackedEstimate", "track", "refine", "inside_fraction", "every_nth", "ObjectTracker"]
