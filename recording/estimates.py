"""Log one pose estimate: estimated boxes and joints in the world, and the estimator's internals.

The internals are what the two flows did on the way: every DFM step's bin distribution per pose
dimension (on the `dfm_step` timeline), the top-N bins that seed the CFM, the CFM residual
trajectory (on `cfm_step`) and the per-stage timings. Everything else is on the `sample` timeline.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from recording import colors, paths
from recording.charts import log_bar_chart, log_bin_distributions, log_document, log_scalar, log_scalar_trajectory
from recording.geometry3d import log_axes, log_boxes
from recording.recorder import RecorderLike
from recording.samples import JOINT_ARROW_LENGTH, log_sample
from sim.geometry import transform_points, transform_vectors

if TYPE_CHECKING:  # perception pulls in torch; a recorder of datasets alone should not pay for it
    from perception.estimator import PoseEstimate

# The first three pose dimensions are Euler angles (radians), the last three translations (metres).
_NUM_ROT = 3


def log_estimate(
    rec: RecorderLike,
    estimate: PoseEstimate,
    index: int | None,
    sample: Mapping[str, Any] | None = None,
    T_world_cam: np.ndarray | None = None,
    part_names: Sequence[str] | None = None,
    *,
    item: int = 0,
) -> None:
    """Log cloud `item` of `estimate` at `index` on the `sample` timeline, in the world frame.

    With `index=None` nothing is set on the `sample` timeline: the estimate goes at the caller's
    current time (an episode logs it at the control step it was made).

    Writes the estimated part boxes (`world/est_boxes`, orange against the green ground truth),
    the estimated joint axes (`world/est_joints`) when the estimate has joints, one bar chart per
    pose dimension and DFM step (`estimator/dfm/<dim>` on `dfm_step`, bars at the bin centres in
    degrees / cm), the top-N bin probabilities (`estimator/topn`, 6 x N bars, dimension-major),
    the CFM residual trajectory (`estimator/cfm/residual` on `cfm_step`, 6 series), a summary
    document (`estimator/summary`) and one scalar per stage (`timings/<stage>`, ms). The trace
    parts need `estimate(..., return_trace=True)`; without a trace (or for the regression
    baseline, which has no bins) they are skipped.

    Args:
        rec: the recorder; nothing happens when it is disabled.
        estimate: a `perception.estimator.PoseEstimate` of B clouds, camera frame.
        index: the sample's index in its dataset, or None (see above).
        sample: the dataset item the estimate is of (needs an `index`); when given, its ground truth is logged too
            (`log_sample`) and the root part's errors go to `estimator/error/{rot_deg,trans_cm}`.
        T_world_cam: (4, 4) camera pose; default the sample's `T_world_cam`, else identity.
        part_names: P part names (the category's `part_names`); "part p" when None.
        item: which cloud of the batch to log.
    """
    if not rec.enabled:
        return
    B = estimate.batch_size
    if not 0 <= item < B:
        raise ValueError(f"item must be in 0..{B - 1} for this batch of {B}. Got {item}.")
    if T_world_cam is None:
        T_world_cam = np.eye(4) if sample is None else sample.get("T_world_cam", np.eye(4))
    T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
    if sample is not None:
        if index is None:
            raise ValueError("log_estimate with a sample needs the sample's index. Got None.")
        # The ground truth in the same frame as the estimate: the sample's own camera is replaced.
        sample = dict(sample, T_world_cam=T_world_cam)
        log_sample(rec, sample, index=index, part_names=part_names)
    if index is not None:
        rec.set_time(paths.SAMPLE, sequence=index)

    T_cam_part = np.asarray(estimate.T_cam_part[item], dtype=np.float64)
    num_parts = len(T_cam_part)
    names = list(part_names) if part_names is not None else [f"part {p}" for p in range(num_parts)]
    if len(names) != num_parts:
        raise ValueError(f"need {num_parts} part names for this estimate. Got {len(names)}.")
    log_boxes(rec, paths.EST_BOXES, T_world_cam @ T_cam_part, estimate.extents[item], color=colors.EST, labels=names)
    _log_joints(rec, estimate, item, T_world_cam)

    trace = estimate.trace
    values = None if trace is None else _display_units(np.asarray(trace.bin_centers, dtype=np.float64))
    if trace is not None:
        log_bin_distributions(rec, paths.ESTIMATOR_DFM, trace.dfm_probs[item], abscissa=values)
        if trace.cfm_states is not None:
            log_scalar_trajectory(rec, paths.ESTIMATOR_CFM_RESIDUAL, trace.cfm_states[item], timeline=paths.CFM_STEP,
                                  names=paths.POSE_DIMS)
    if estimate.top_probs is not None:
        log_bar_chart(rec, paths.ESTIMATOR_TOPN, np.asarray(estimate.top_probs[item]).reshape(-1))

    errors = None if sample is None else root_errors(estimate, sample, item)
    if errors is not None:
        log_scalar(rec, paths.ESTIMATOR_ERROR_ROT, errors[0])
        log_scalar(rec, paths.ESTIMATOR_ERROR_TRANS, errors[1])
    for stage, ms in estimate.timings_ms.items():
        log_scalar(rec, paths.timing(stage), float(ms))
    log_document(rec, paths.ESTIMATOR_SUMMARY, _describe(estimate, item, index, values, errors))


def root_errors(estimate: PoseEstimate, sample: Mapping[str, Any], item: int = 0) -> tuple[float, float]:
    """Root-part rotation error (degrees, up to the category's symmetry) and translation error (cm).

    The same measures as the evaluation report (`perception.metrics`), for one cloud.
    """
    from perception.metrics import rotation_errors_deg, translation_errors_cm
    from sim.categories import get_category

    T_gt = np.asarray(sample["T_cam_part"], dtype=np.float64).reshape(-1, 4, 4)[0]
    sym = get_category(str(sample["category"])).symmetry_order(bool(sample.get("handle_visible", True)))
    rot = rotation_errors_deg(estimate.R[item, :1], T_gt[None, :3, :3], np.array([sym]))[0]
    trans = translation_errors_cm(estimate.t[item, :1], T_gt[None, :3, 3])[0]
    return float(rot), float(trans)


def _log_joints(rec: RecorderLike, estimate: PoseEstimate, item: int, T_world_cam: np.ndarray) -> None:
    axes = np.asarray(estimate.joint_axis, dtype=np.float64)
    if axes.ndim != 3 or axes.shape[1] == 0:
        return  # rigid category: nothing to draw
    origins = np.asarray(estimate.joint_origin[item], dtype=np.float64)
    states = np.asarray(estimate.joint_state[item], dtype=np.float64)
    types = [str(t) for t in estimate.joint_type]
    if len(types) != len(states):
        types = ["joint"] * len(states)
    log_axes(
        rec,
        paths.EST_JOINTS,
        transform_points(T_world_cam, origins),
        transform_vectors(T_world_cam, axes[item]),
        length=JOINT_ARROW_LENGTH,
        color=colors.EST_JOINT,
        labels=[f"{t} {s:.3f}" for t, s in zip(types, states)],
    )


def _display_units(bin_centers: np.ndarray) -> np.ndarray:
    """(6, K) bin centres in radians / metres -> degrees / centimetres, the units people read."""
    out = bin_centers.copy()
    out[:_NUM_ROT] = np.degrees(out[:_NUM_ROT])
    out[_NUM_ROT:] *= 100.0
    return out


def _describe(
    estimate: PoseEstimate,
    item: int,
    index: int | None,
    values: np.ndarray | None,
    errors: tuple[float, float] | None,
) -> str:
    of = "" if index is None else f" of sample {index}"
    lines = [f"**estimate{of}** (working frame: {estimate.frame})"]
    if errors is not None:
        lines.append(f"- root error: {errors[0]:.1f} deg, {errors[1]:.2f} cm")
    ext = np.asarray(estimate.extents[item]) * 100.0
    lines.append("- extents (cm): " + "; ".join(" x ".join(f"{v:.1f}" for v in e) for e in ext))
    if estimate.top_bins is not None and estimate.top_probs is not None:
        top_bins, top_probs = np.asarray(estimate.top_bins[item]), np.asarray(estimate.top_probs[item])
        lines += ["", f"| dim | top-{top_bins.shape[-1]} bins: index (value) probability |", "|---|---|"]
        for d, dim in enumerate(paths.POSE_DIMS):
            unit = "deg" if d < _NUM_ROT else "cm"
            cells = []
            for b, p in zip(top_bins[d], top_probs[d]):
                value = "" if values is None else f" ({values[d, int(b)]:.1f} {unit})"
                cells.append(f"{int(b)}{value} {float(p):.3f}")
            lines.append(f"| {dim} | " + ", ".join(cells) + " |")
        lines.append("")
    lines.append("- timings (ms): " + ", ".join(f"{k} {float(v):.1f}" for k, v in estimate.timings_ms.items()))
    return "\n".join(lines)
