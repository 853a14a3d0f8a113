"""Non-spatial logging helpers: scalar series, text, bar charts and per-step bin distributions."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from recording import colors, paths
from recording._args import ColorLike, as_array, as_labels
from recording.recorder import RecorderLike


def log_scalar(rec: RecorderLike, path: str, value: float | np.ndarray) -> None:
    """One point of a time series at the current time; a (D,) value plots D series.

    Args:
        value: a float or (D,) floats.
    """
    if not rec.enabled:
        return
    rec.log(path, rr.Scalars(np.atleast_1d(np.asarray(value, dtype=np.float64))))


def log_scalar_trajectory(
    rec: RecorderLike,
    path: str,
    values: np.ndarray,
    *,
    timeline: str = paths.CFM_STEP,
    names: Sequence[str] | None = None,
    start: int = 0,
) -> None:
    """A whole trajectory at once, one row per step on `timeline`, e.g. the CFM residual.

    The step timeline is switched off again afterwards so later logs do not carry a stale step.

    Args:
        values: (S, D) values for S steps; or (S,) for one series.
        timeline: the step timeline.
        names: D series names for the plot legend (logged static), e.g. `paths.POSE_DIMS`.
        start: `timeline` value of the first step (see `paths.DFM_STEP`: trajectories run back to back).
    """
    if not rec.enabled:
        return
    values = np.asarray(values, dtype=np.float64)
    values = values.reshape(len(values), -1)
    if names is not None:
        rec.log(path, rr.SeriesLines(names=as_labels(names, values.shape[1])), static=True)
    for step, row in enumerate(values, start=int(start)):
        rec.set_time(timeline, sequence=step)
        rec.log(path, rr.Scalars(row))
    rec.disable_timeline(timeline)


def log_text(rec: RecorderLike, path: str, text: str, *, level: str | None = None) -> None:
    """A log line (episode phase, outcome) at the current time.

    Args:
        level: rerun text-log level, e.g. "INFO", "WARN", "ERROR".
    """
    if not rec.enabled:
        return
    rec.log(path, rr.TextLog(str(text), level=level))


def log_document(rec: RecorderLike, path: str, markdown: str) -> None:
    """A markdown document that replaces the previous one (per-sample info)."""
    if not rec.enabled:
        return
    rec.log(path, rr.TextDocument(str(markdown), media_type=rr.MediaType.MARKDOWN))


def log_bar_chart(rec: RecorderLike, path: str, values: np.ndarray, *, color: ColorLike | None = None) -> None:
    """A bar chart, e.g. top-N bin probabilities.

    Args:
        values: (K,) bar heights.
    """
    if not rec.enabled:
        return
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    rec.log(path, rr.BarChart(values, color=None if color is None else np.asarray(color, dtype=np.uint8)))


def log_bin_distributions(
    rec: RecorderLike,
    path_prefix: str,
    probs: np.ndarray,
    *,
    dim_names: Sequence[str] = paths.POSE_DIMS,
    timeline: str = paths.DFM_STEP,
    abscissa: np.ndarray | None = None,
    start: int = 0,
    marks: np.ndarray | None = None,
    mark_color: ColorLike = colors.GT,
) -> None:
    """Each pose dimension's bin distribution at every discrete-flow step.

    Writes one bar chart per dimension at `path_prefix/<dim>`, one row per step on `timeline`;
    the step timeline is switched off again afterwards. With `marks`, each dimension's chart gets
    a child `.../<dim>/truth` (`paths.TRUTH_MARK`): one narrow bar at the marked bin, as tall as
    the step's highest bar, so a bar chart view of `<dim>` (which shows its children) tells at a
    glance whether the distribution peaks there.

    Args:
        path_prefix: parent path, normally `paths.ESTIMATOR_DFM`.
        probs: (S, D, K) probabilities over K bins for D dimensions at S steps.
        dim_names: D entity names, the six pose dimensions by default.
        timeline: the step timeline.
        abscissa: (D, K) x position of every bar (e.g. bin centres in degrees / cm); bars are then
            one bin spacing wide. None places bar k at x = k.
        start: `timeline` value of the first step (see `paths.DFM_STEP`: estimates run back to back).
        marks: (D,) bin index to mark per dimension (e.g. the true bin), or None.
        mark_color: RGB of the marker bars.
    """
    if not rec.enabled:
        return
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim != 3 or probs.shape[1] != len(dim_names):
        raise ValueError(f"probs must be (S, {len(dim_names)}, K). Got {probs.shape}.")
    x = widths = None
    if abscissa is not None:
        x = as_array(abscissa, probs.shape[1:], "abscissa")
        # Median spacing: a periodic grid stored wrapped has one negative jump, ignored here.
        widths = np.median(np.abs(np.diff(x, axis=-1)), axis=-1) if x.shape[-1] > 1 else np.ones(len(x))
    if marks is not None:
        marks = np.asarray(marks, dtype=np.int64).reshape(-1)
        K = probs.shape[2]
        if marks.shape != (probs.shape[1],) or marks.min() < 0 or marks.max() >= K:
            raise ValueError(f"marks must be {probs.shape[1]} bin indices in 0..{K - 1}. Got {marks.tolist()}.")
        mark_x = marks.astype(np.float64) if x is None else x[np.arange(len(marks)), marks]
        mark_w = np.ones(len(marks)) if widths is None else widths
        rgba = np.asarray(mark_color, dtype=np.uint8)
    dim_paths = [f"{path_prefix}/{name}" for name in dim_names]
    for step in range(probs.shape[0]):
        rec.set_time(timeline, sequence=int(start) + step)
        for d, dim_path in enumerate(dim_paths):
            if x is None:
                rec.log(dim_path, rr.BarChart(probs[step, d]))
            else:
                rec.log(dim_path, rr.BarChart(probs[step, d], abscissa=x[d], widths=float(widths[d])))
            if marks is not None:
                # A third of a bin wide, drawn over the distribution's own bar there, which shows on both sides.
                rec.log(f"{dim_path}/{paths.TRUTH_MARK}",
                        rr.BarChart([probs[step, d].max()], abscissa=[mark_x[d]], widths=[mark_w[d] / 3.0],
                                    color=rgba))
    rec.disable_timeline(timeline)
