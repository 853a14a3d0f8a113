"""Log one pose estimate: estimated boxes and joints in the world, and the estimator's internals.

The internals are what the two flows did on the way: every DFM step's bin distribution per pose
dimension (on the `dfm_step` timeline), with the true bin marked when the truth is known, the
top-N bins that seed the CFM, the CFM residual trajectory (on `cfm_step`) and the per-stage
timings. Every estimate of a recording has its own stretch of both step timelines and its number
on the `estimate` timeline (see `paths.DFM_STEP`); everything else is on the `sample` timeline.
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
    truth: Mapping[str, Any] | None = None,
    number: int | None = None,
    first_steps: tuple[int, int] | None = None,
) -> tuple[int, int]:
    """Log cloud `item` of `estimate` at `index` on the `sample` timeline, in the world frame.

    With `index=None` nothing is set on the `sample` timeline: the estimate goes at the caller's
    current time (an episode logs it at the control step it was made).

    Writes the estimated part boxes (`world/est_boxes`, orange against the green ground truth),
    the estimated joint axes (`world/est_joints`) when the estimate has joints, one bar chart per
    pose dimension and DFM step (`estimator/dfm/<dim>` on `dfm_step`, bars at the bin centres in
    degrees / cm) with, when the truth is known, a marker bar at the true bin
    (`estimator/dfm/<dim>/truth`, green), the top-N bin probabilities (`estimator/topn`, 6 x N
    bars, dimension-major), the CFM residual trajectory (`estimator/cfm/residual` on `cfm_step`,
    6 series), a summary document (`estimator/summary`: top-N bins, true bins, errors) and one
    scalar per stage (`timings/<stage>`, ms). The trace parts need
    `estimate(..., return_trace=True)`; without a trace (or for the regression baseline, which
    has no bins) they are skipped.

    Estimate `number` n of a recording takes steps n * S .. n * S + S - 1 on `dfm_step` (S DFM
    steps; likewise on `cfm_step`), or, given `first_steps` (d, c), steps d .. d + S - 1 and
    c .. c + S' - 1 (estimates whose traces differ in length, as a tracker's cold starts and
    tracked views do), so no two estimates overwrite each other's flow there; everything this
    call logs carries n on the `estimate` timeline. Returns the (dfm_step, cfm_step) the next
    estimate's flow starts at.

    Args:
        rec: the recorder; nothing happens when it is disabled.
        estimate: a `perception.estimator.PoseEstimate` of B clouds, camera frame.
        index: the sample's index in its dataset, or None (see above).
        sample: the dataset item the estimate is of (needs an `index`); when given, its ground truth is logged too
            (`log_sample`) and serves as `truth`.
        T_world_cam: (4, 4) camera pose; default the sample's `T_world_cam`, else identity.
        part_names: P part names (the category's `part_names`); "part p" when None.
        item: which cloud of the batch to log.
        truth: the true pose in the dataset format (`T_cam_part` (P, 4, 4) in this estimate's
            camera frame, `category`, `handle_visible`) when it is known but not to be drawn (an
            episode draws its own); then the root part's errors go to
            `estimator/error/{rot_deg,trans_cm}` and the true bins are marked. Default: `sample`.
        number: this estimate's number in the recording; default `index`, else 0.
    """
    if not rec.enabled:
        return (0, 0) if first_steps is None else first_steps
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
    if truth is None:
        truth = sample
    number = int(number if number is not None else index if index is not None else 0)
    if number < 0:
        raise ValueError(f"number must be >= 0. Got {number}.")
    rec.set_time(paths.ESTIMATE, sequence=number)

    T_cam_part = np.asarray(estimate.T_cam_part[item], dtype=np.float64)
    num_parts = len(T_cam_part)
    names = list(part_names) if part_names is not None else [f"part {p}" for p in range(num_parts)]
    if len(names) != num_parts:
        raise ValueError(f"need {num_parts} part names for this estimate. Got {len(names)}.")
    log_boxes(rec, paths.EST_BOXES, T_world_cam @ T_cam_part, estimate.extents[item], color=colors.EST, labels=names)
    _log_joints(rec, estimate, item, T_world_cam)

    diagnostics = estimate.diagnostics
    trace = None if diagnostics is None else diagnostics.trace
    values = None if trace is None else _display_units(np.asarray(trace.bin_centers, dtype=np.float64))
    truth_bins = None if truth is None else true_bins(estimate, truth, item)
    steps: dict[str, tuple[int, int]] = {}
    S_dfm = 0 if trace is None else trace.dfm_probs.shape[1]
    S_cfm = 0 if trace is None or trace.cfm_states is None else trace.cfm_states.shape[1]
    dfm_start, cfm_start = (number * S_dfm, number * S_cfm) if first_steps is None else first_steps
    if S_dfm:
        log_bin_distributions(rec, paths.ESTIMATOR_DFM, trace.dfm_probs[item], abscissa=values, start=dfm_start,
                              marks=truth_bins)
        steps[paths.DFM_STEP] = (dfm_start, dfm_start + S_dfm - 1)
    if S_cfm:
        log_scalar_trajectory(rec, paths.ESTIMATOR_CFM_RESIDUAL, trace.cfm_states[item], timeline=paths.CFM_STEP,
                              names=paths.POSE_DIMS, start=cfm_start)
        steps[paths.CFM_STEP] = (cfm_start, cfm_start + S_cfm - 1)
    if diagnostics is not None and diagnostics.top_probs is not None:
        log_bar_chart(rec, paths.ESTIMATOR_TOPN, np.asarray(diagnostics.top_probs[item]).reshape(-1))

    errors = None if truth is None else root_errors(estimate, truth, item)
    if errors is not None:
        log_scalar(rec, paths.ESTIMATOR_ERROR_ROT, errors[0])
        log_scalar(rec, paths.ESTIMATOR_ERROR_TRANS, errors[1])
    for stage, ms in estimate.timings_ms.items():
        log_scalar(rec, paths.timing(stage), float(ms))
    log_document(rec, paths.ESTIMATOR_SUMMARY,
                 _describe(estimate, item, index, number, values, errors, truth_bins, steps))
    # Later logs (the next sample's ground truth, an episode's robot) belong to no estimate.
    rec.disable_timeline(paths.ESTIMATE)
    return dfm_start + S_dfm, cfm_start + S_cfm


def root_errors(estimate: PoseEstimate, sample: Mapping[str, Any], item: int = 0) -> tuple[float, float]:
    """Root-part rotation error (degrees, up to the category's symmetry) and translation error (cm).

    The same measures as the evaluation report (`perception.metrics`), for one cloud.
    """
    from perception.metrics import rotation_errors_deg, translation_errors_cm
    from perception.processor import symmetry_order

    T_gt = np.asarray(sample["T_cam_part"], dtype=np.float64).reshape(-1, 4, 4)[0]
    sym = symmetry_order(str(sample["category"]), bool(sample.get("handle_visible", True)))
    rot = rotation_errors_deg(estimate.R[item, :1], T_gt[None, :3, :3], np.array([sym]))[0]
    trans = translation_errors_cm(estimate.t[item, :1], T_gt[None, :3, 3])[0]
    return float(rot), float(trans)


def true_bins(estimate: PoseEstimate, truth: Mapping[str, Any], item: int = 0) -> np.ndarray | None:
    """(6,) the root's true bin per pose dimension, as the DFM was trained to find it; None without bins.

    Needs a trace that carries its bin grid (`EstimateTrace.bins`); the same placement as the
    evaluation's GT-in-top-N figures (`perception.evaluate.true_bins`).
    """
    d = estimate.diagnostics
    if d is None or d.trace is None or d.trace.bins is None:
        return None
    from perception.evaluate import true_bins as place
    from perception.processor import symmetry_order

    T_gt = np.asarray(truth["T_cam_part"], dtype=np.float64).reshape(-1, 4, 4)[:1]
    sym = symmetry_order(str(truth["category"]), bool(truth.get("handle_visible", True)))
    sl = slice(item, item + 1)
    return place(d.trace.bins, d.frame, d.R_work_cam[sl], d.centroid[sl], T_gt, np.array([sym]))[0]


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


def _bin_text(values: np.ndarray | None, dim: int, b: int) -> str:
    """Bin `b` of dimension `dim` as "index (value unit)"."""
    if values is None:
        return str(b)
    return f"{b} ({values[dim, b]:.1f} deg)" if dim < _NUM_ROT else f"{b} ({values[dim, b]:.2f} cm)"


def _describe(
    estimate: PoseEstimate,
    item: int,
    index: int | None,
    number: int,
    values: np.ndarray | None,
    errors: tuple[float, float] | None,
    truth_bins: np.ndarray | None,
    steps: Mapping[str, tuple[int, int]],
) -> str:
    of = "" if index is None else f" of sample {index}"
    d = estimate.diagnostics
    frame = "" if d is None else f" (working frame: {d.frame})"
    lines = [f"**estimate {number}{of}**{frame}"]
    if steps:
        lines.append("- flow steps: " + ", ".join(f"{t} {a}..{b}" for t, (a, b) in steps.items()))
    if errors is not None:
        lines.append(f"- root error: {errors[0]:.1f} deg, {errors[1]:.2f} cm")
    ext = np.asarray(estimate.extents[item]) * 100.0
    lines.append("- extents (cm): " + "; ".join(" x ".join(f"{v:.1f}" for v in e) for e in ext))
    if d is not None and d.top_bins is not None and d.top_probs is not None:
        top_bins, top_probs = np.asarray(d.top_bins[item]), np.asarray(d.top_probs[item])
        header = f"| dim | top-{top_bins.shape[-1]} bins: index (value) probability |"
        if truth_bins is not None:
            header += " true bin (rank in top-N) |"
        lines += ["", header, "|---|---|" + ("---|" if truth_bins is not None else "")]
        for d, dim in enumerate(paths.POSE_DIMS):
            cells = [f"{_bin_text(values, d, int(b))} {float(p):.3f}" for b, p in zip(top_bins[d], top_probs[d])]
            row = f"| {dim} | " + ", ".join(cells) + " |"
            if truth_bins is not None:
                t = int(truth_bins[d])
                ranks = np.flatnonzero(top_bins[d] == t)
                rank = f"#{int(ranks[0]) + 1}" if len(ranks) else "not in top-N"
                row += f" {_bin_text(values, d, t)} ({rank}) |"
            lines.append(row)
        lines.append("")
    lines.append("- timings (ms): " + ", ".join(f"{k} {float(v):.1f}" for k, v in estimate.timings_ms.items()))
    return "\n".join(lines)
