"""Log one dataset sample: camera, depth, segmentation, labelled points, part boxes, joint axes."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from recording import colors, paths
from recording.camera import log_depth, log_part_annotations, log_pinhole, log_segmentation, part_class_ids
from recording.charts import log_document
from recording.geometry3d import log_axes, log_boxes, log_points
from recording.recorder import RecorderLike
from sim.categories.spec import JOINT_TYPES
from sim.geometry import transform_points, transform_vectors

JOINT_ARROW_LENGTH = 0.10  # metres; long enough to read the direction, short enough not to clutter


def log_sample(
    rec: RecorderLike,
    sample: Mapping[str, Any],
    depth: np.ndarray | None = None,
    seg: np.ndarray | None = None,
    *,
    index: int,
    part_names: Sequence[str] | None = None,
) -> None:
    """Log one dataset sample at `index` on the `sample` timeline, in the world frame.

    Camera-frame quantities are mapped to the world with `T_world_cam`, so the camera frustum,
    the depth image back-projected under it and the labelled points coincide in the 3D view.

    Args:
        rec: the recorder; nothing happens when it is disabled.
        sample: a dataset item (DESIGN.md keys): `points` (N, 3) camera frame, `part_labels` (N,),
            `T_cam_part` (P, 4, 4), `part_extents` (P, 3), `joint_type` (J,) names or indices
            into `JOINT_TYPES`, `joint_axis` (J, 3) and `joint_origin` (J, 3) camera frame,
            `joint_state` (J,), `category`, `intrinsics` (3, 3), `T_world_cam` (4, 4) (identity
            when absent: the world is then the camera frame). `instance_id` and
            `handle_visible` are shown when present.
        depth: (H, W) metric z-depth rendered for this sample, or None.
        seg: (H, W) part index per pixel (negative for background), or None.
        index: the sample's index in its dataset.
        part_names: P part names (the category's `part_names`); "part p" when None.
    """
    if not rec.enabled:
        return
    rec.set_time(paths.SAMPLE, sequence=index)

    T_world_cam = np.asarray(sample.get("T_world_cam", np.eye(4)), dtype=np.float64)
    T_cam_part = np.asarray(sample["T_cam_part"], dtype=np.float64).reshape(-1, 4, 4)
    num_parts = len(T_cam_part)
    names = list(part_names) if part_names is not None else [f"part {p}" for p in range(num_parts)]
    if len(names) != num_parts:
        raise ValueError(f"need {num_parts} part names for this sample. Got {len(names)}.")

    # Part colours and names for the points and the segmentation image (both below `world`).
    log_part_annotations(rec, paths.WORLD, names)

    intrinsics = np.asarray(sample["intrinsics"], dtype=np.float64)
    log_pinhole(rec, paths.CAMERA, intrinsics, T_world_cam, _resolution(intrinsics, depth, seg))
    if depth is not None:
        log_depth(rec, paths.CAMERA_DEPTH, depth)
    if seg is not None:
        log_segmentation(rec, paths.CAMERA_SEGMENTATION, seg)

    points_world = transform_points(T_world_cam, np.asarray(sample["points"], dtype=np.float64))
    log_points(rec, paths.POINTS, points_world, class_ids=part_class_ids(sample["part_labels"]))

    log_boxes(
        rec, paths.GT_BOXES, T_world_cam @ T_cam_part, sample["part_extents"], color=colors.GT, labels=names
    )

    # Rigid objects log an empty set, so an articulated sample's arrows never linger past it.
    axes = np.asarray(sample.get("joint_axis", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    origins = np.asarray(sample.get("joint_origin", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    types = [joint_type_name(t) for t in np.atleast_1d(sample.get("joint_type", []))]
    states = np.atleast_1d(np.asarray(sample.get("joint_state", []), dtype=np.float64))
    log_axes(
        rec,
        paths.GT_JOINTS,
        transform_points(T_world_cam, origins),
        transform_vectors(T_world_cam, axes),
        length=JOINT_ARROW_LENGTH,
        color=colors.GT_JOINT,
        labels=[f"{t} {s:.3f}" for t, s in zip(types, states)],
    )

    log_document(rec, paths.SAMPLE_INFO, _describe(sample, index, names, types, states))


def joint_type_name(joint_type: Any) -> str:
    """A joint type as stored in a dataset (name, bytes or index into `JOINT_TYPES`) -> its name."""
    if isinstance(joint_type, bytes):
        return joint_type.decode()
    if isinstance(joint_type, (int, np.integer)):
        return JOINT_TYPES[int(joint_type)]
    return str(joint_type)


def _resolution(intrinsics: np.ndarray, depth: np.ndarray | None, seg: np.ndarray | None) -> tuple[int, int]:
    # The image itself is the truth; without one, a centred principal point implies the size.
    for image in (depth, seg):
        if image is not None:
            h, w = np.shape(image)[:2]
            return int(w), int(h)
    return int(round(2 * intrinsics[0, 2])), int(round(2 * intrinsics[1, 2]))


def _describe(
    sample: Mapping[str, Any], index: int, names: Sequence[str], types: Sequence[str], states: np.ndarray
) -> str:
    lines = [f"**sample {index}**: {sample.get('category', '?')}"]
    if "instance_id" in sample:
        lines.append(f"- instance: {int(np.asarray(sample['instance_id']))}")
    if "handle_visible" in sample:
        lines.append(f"- handle visible: {bool(np.asarray(sample['handle_visible']))}")
    lines.append(f"- points: {len(np.asarray(sample['points']))}; parts: {', '.join(names)}")
    for j, (t, s) in enumerate(zip(types, states)):
        unit = "rad" if t == "revolute" else "m"
        lines.append(f"- joint {j}: {t}, state {s:.4f} {unit}")
    return "\n".join(lines)
