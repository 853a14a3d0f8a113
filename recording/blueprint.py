"""One viewer layout per kind of recording: what a person sees on opening it.

- generate: the scene in 3D, the depth and segmentation images, the sample's description;
- evaluate: the same, plus the estimator's internals (DFM bars per pose dimension, top-N, CFM
  residual), per-sample errors, the estimate's summary and the stage timings;
- episode: the robot's world, the camera, the estimator's internals, the episode's log, state
  plots and summary;
- benchmark: the running success rate per category, and nothing else.
"""
from __future__ import annotations

from typing import Literal

import rerun.blueprint as rrb

from recording import paths

RecordingKind = Literal["generate", "evaluate", "episode", "benchmark"]
KINDS: tuple[str, ...] = ("generate", "evaluate", "episode", "benchmark")
# The timeline each kind's time panel starts on.
TIMELINES: dict[str, str] = {"generate": paths.SAMPLE, "evaluate": paths.SAMPLE, "episode": paths.CONTROL_STEP,
                             "benchmark": paths.EPISODE}


def blueprint(kind: RecordingKind) -> rrb.Blueprint:
    """The layout of a `kind` recording, to pass as a sink's default blueprint.

    Raises:
        ValueError: an unknown kind.
    """
    if kind not in KINDS:
        raise ValueError(f"recording kind must be one of {KINDS}. Got {kind!r}.")
    if kind == "benchmark":
        root = rrb.TimeSeriesView(name="Success rate (%)", origin=paths.BENCHMARK)
    else:
        world = rrb.Spatial3DView(name="World", origin=paths.WORLD)
        right = rrb.Vertical(*_right_column(kind), row_shares=[2, 2, 1] if kind != "generate" else [2, 1])
        root = rrb.Horizontal(world, right, column_shares=[3, 2])
    return rrb.Blueprint(root, rrb.TimePanel(timeline=TIMELINES[kind]), collapse_panels=False)


def _right_column(kind: str) -> list:
    # The depth image under the pinhole is back-projected into the 3D view as a second cloud.
    images = rrb.Horizontal(
        rrb.Spatial2DView(name="Depth", origin=paths.CAMERA, contents=f"$origin/{_leaf(paths.CAMERA_DEPTH)}"),
        rrb.Spatial2DView(
            name="Segmentation", origin=paths.CAMERA, contents=f"$origin/{_leaf(paths.CAMERA_SEGMENTATION)}"
        ),
    )
    if kind == "generate":
        return [images, rrb.TextDocumentView(name="Sample", origin=paths.SAMPLE_INFO)]
    # One bar chart per pose dimension: scrub the `dfm_step` timeline to watch the flow sharpen.
    estimator = rrb.Grid(
        *[rrb.BarChartView(name=f"DFM {dim}", origin=paths.dfm_dim(dim)) for dim in paths.POSE_DIMS],
        rrb.BarChartView(name="Top-N", origin=paths.ESTIMATOR_TOPN),
        rrb.TimeSeriesView(name="CFM residual", origin=paths.ESTIMATOR_CFM_RESIDUAL),
        grid_columns=4,
        name="Estimator",
    )
    if kind == "evaluate":
        # Per-sample errors first: they say which samples to look at.
        plots = rrb.Tabs(
            rrb.TimeSeriesView(name="Errors", origin=paths.ESTIMATOR_ERROR),
            rrb.TextDocumentView(name="Estimate", origin=paths.ESTIMATOR_SUMMARY),
            rrb.TimeSeriesView(name="Timings", origin=paths.TIMINGS),
            rrb.TextDocumentView(name="Sample", origin=paths.SAMPLE_INFO),
            name="Plots",
        )
    else:
        # Phase, plan and outcome lines; the state plots say when the grip closed and the object rose.
        plots = rrb.Tabs(
            rrb.TextLogView(name="Episode", origin=paths.EPISODE_ROOT),
            rrb.TimeSeriesView(name="Episode state", origin=paths.EPISODE_STATE),
            rrb.TextDocumentView(name="Episode info", origin=paths.EPISODE_INFO),
            rrb.TextDocumentView(name="Estimate", origin=paths.ESTIMATOR_SUMMARY),
            rrb.TimeSeriesView(name="Timings", origin=paths.TIMINGS),
            name="Plots",
        )
    return [images, estimator, plots]


def _leaf(path: str) -> str:
    # Child name relative to its parent, so the 2D view contents stay tied to the constants.
    return path.rsplit("/", 1)[-1]
