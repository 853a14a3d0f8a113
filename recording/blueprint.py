"""The default viewer layout: what a person sees on opening any of the project's recordings."""
from __future__ import annotations

import rerun.blueprint as rrb

from recording import paths


def default_blueprint(timeline: str = paths.SAMPLE) -> rrb.Blueprint:
    """Layout: the 3D world on the left; camera images, plots and estimator internals on the right.

    Views whose entities a recording never logs simply stay empty, so one layout serves
    `generate`, `evaluate` and `episode` alike.

    Args:
        timeline: the timeline the time panel starts on (`sample` for datasets, `control_step`
            for episodes).

    Returns:
        The blueprint, to pass as a sink's default blueprint.
    """
    # The depth image under the pinhole is back-projected into this view as a second cloud.
    world = rrb.Spatial3DView(name="World", origin=paths.WORLD)
    images = rrb.Horizontal(
        rrb.Spatial2DView(name="Depth", origin=paths.CAMERA, contents=f"$origin/{_leaf(paths.CAMERA_DEPTH)}"),
        rrb.Spatial2DView(
            name="Segmentation", origin=paths.CAMERA, contents=f"$origin/{_leaf(paths.CAMERA_SEGMENTATION)}"
        ),
    )
    # One bar chart per pose dimension: scrub the `dfm_step` timeline to watch the flow sharpen.
    bins = rrb.Grid(
        *[rrb.BarChartView(name=f"DFM {dim}", origin=paths.dfm_dim(dim)) for dim in paths.POSE_DIMS],
        rrb.BarChartView(name="Top-N", origin=paths.ESTIMATOR_TOPN),
        rrb.TimeSeriesView(name="CFM residual", origin=paths.ESTIMATOR_CFM_RESIDUAL),
        grid_columns=4,
        name="Estimator",
    )
    # Per-sample errors first: on an `evaluate` recording they say which samples to look at.
    plots = rrb.Tabs(
        rrb.TimeSeriesView(name="Errors", origin=paths.ESTIMATOR_ERROR),
        rrb.TextDocumentView(name="Estimate", origin=paths.ESTIMATOR_SUMMARY),
        rrb.TimeSeriesView(name="Timings", origin=paths.TIMINGS),
        rrb.TimeSeriesView(name="Benchmark", origin=paths.BENCHMARK),
        # Phase, plan and outcome lines; the state plots say when the grip closed and the object rose.
        rrb.TextLogView(name="Episode", origin=paths.EPISODE_ROOT),
        rrb.TimeSeriesView(name="Episode state", origin=paths.EPISODE_STATE),
        rrb.TextDocumentView(name="Episode info", origin=paths.EPISODE_INFO),
        rrb.TextDocumentView(name="Sample", origin=paths.SAMPLE_INFO),
        name="Plots",
    )
    right = rrb.Vertical(images, bins, plots, row_shares=[2, 2, 1])
    return rrb.Blueprint(
        rrb.Horizontal(world, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=timeline),
        collapse_panels=False,
    )


def _leaf(path: str) -> str:
    # Child name relative to its parent, so the 2D view contents stay tied to the constants.
    return path.rsplit("/", 1)[-1]
