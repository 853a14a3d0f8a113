"""Thin rerun logging for all three packages; the only place that imports rerun.

Open a recorder with `open_recorder(save, spawn=..., kind=...)` (a `NullRecorder` when recording is off),
then call the `log_*` functions with numpy arrays; entity paths and timelines are in `paths`.
"""
from recording import paths
from recording.blueprint import KINDS as RECORDING_KINDS, blueprint
from recording.camera import log_depth, log_part_annotations, log_pinhole, log_segmentation, part_class_ids
from recording.charts import (
    log_bar_chart,
    log_bin_distributions,
    log_document,
    log_scalar,
    log_scalar_trajectory,
    log_text,
)
from recording.geometry3d import (
    log_axes,
    log_boxes,
    log_clear,
    log_grippers,
    log_line_strips,
    log_mesh,
    log_points,
    log_pose_frames,
    log_transform,
)
from recording.readback import RecordingSummary, read_component, read_entities, read_recording
from recording.recorder import NullRecorder, Recorder, RecorderLike, open_recorder
from recording.estimates import log_estimate, root_errors, true_bins
from recording.episodes import EpisodeRecorder, episode_observer
from recording.benchmarks import log_benchmark_trials
from recording.samples import log_sample

__all__ = [
    "paths",
    "blueprint",
    "RECORDING_KINDS",
    "Recorder",
    "NullRecorder",
    "RecorderLike",
    "open_recorder",
    "log_sample",
    "log_benchmark_trials",
    "log_estimate",
    "EpisodeRecorder",
    "episode_observer",
    "root_errors",
    "true_bins",
    "log_axes",
    "log_bar_chart",
    "log_bin_distributions",
    "log_boxes",
    "log_clear",
    "log_depth",
    "log_document",
    "log_grippers",
    "log_line_strips",
    "log_mesh",
    "log_part_annotations",
    "log_pinhole",
    "log_points",
    "log_pose_frames",
    "log_scalar",
    "log_scalar_trajectory",
    "log_segmentation",
    "log_text",
    "log_transform",
    "part_class_ids",
    "RecordingSummary",
    "read_component",
    "read_entities",
    "read_recording",
]
