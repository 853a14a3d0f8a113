"""3D logging helpers: poses, points, boxes, arrows, gripper frames, polylines and meshes.

Every function takes a recorder first and returns at once when recording is off. Poses are
`T_frame_x` (..., 4, 4) matrices in metres, positions are in the frame of the entity logged to;
colours are RGB 0..255, one for all instances or one per instance. Pass `static=True` for things
that never change (meshes, the table).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from recording import colors
from recording._args import ColorLike, as_array, as_colors, as_labels
from recording.recorder import RecorderLike
from sim.geometry import matrix_to_quat, transform_points


def log_transform(rec: RecorderLike, path: str, T: np.ndarray, *, static: bool = False) -> None:
    """Place entity `path` (and its children) at pose `T` relative to its parent entity.

    Args:
        T: (4, 4) rigid transform parent <- path.
    """
    if not rec.enabled:
        return
    T = as_array(T, (4, 4), "T")
    rec.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=static)


def log_clear(rec: RecorderLike, path: str, *, recursive: bool = False) -> None:
    """Clear entity `path` from now on (and its children with `recursive`), e.g. a plan given up."""
    if not rec.enabled:
        return
    rec.log(path, rr.Clear(recursive=recursive))


def log_points(
    rec: RecorderLike,
    path: str,
    points: np.ndarray,
    *,
    color: ColorLike | None = None,
    class_ids: np.ndarray | None = None,
    radius: float = 0.002,
    static: bool = False,
) -> None:
    """A point cloud.

    Args:
        points: (N, 3) positions in the frame of entity `path`.
        color: one RGB or (N, 3).
        class_ids: (N,) ids looked up in the nearest annotation context (name and colour).
        radius: point radius in metres.
    """
    if not rec.enabled:
        return
    points = as_array(points, (-1, 3), "points")
    ids = None if class_ids is None else np.asarray(class_ids, dtype=np.uint16).reshape(len(points))
    rec.log(path, rr.Points3D(points, colors=as_colors(color), class_ids=ids, radii=radius), static=static)


def log_boxes(
    rec: RecorderLike,
    path: str,
    T_frame_box: np.ndarray,
    extents: np.ndarray,
    *,
    color: ColorLike | None = None,
    labels: Sequence[str] | None = None,
    class_ids: np.ndarray | None = None,
    radius: float = 0.002,
    solid: bool = False,
    static: bool = False,
) -> None:
    """Oriented 3D boxes drawn as wireframes (or filled, with `solid`).

    Args:
        T_frame_box: (B, 4, 4) box poses; the box centre is the frame origin, its edges run
            along the frame axes.
        extents: (B, 3) full edge lengths along the box x, y, z axes, metres.
        color: one RGB or (B, 3).
        labels: B strings shown next to the boxes.
        class_ids: (B,) annotation-context ids.
        radius: wire radius in metres.
        solid: draw filled boxes (e.g. the table) instead of wireframes.
    """
    if not rec.enabled:
        return
    T = as_array(T_frame_box, (-1, 4, 4), "T_frame_box")
    extents = as_array(extents, (len(T), 3), "extents")
    rec.log(
        path,
        rr.Boxes3D(
            centers=T[:, :3, 3],
            half_sizes=extents / 2.0,
            # Both the project and rerun order quaternions (x, y, z, w).
            quaternions=matrix_to_quat(T[:, :3, :3]),
            colors=as_colors(color),
            labels=as_labels(labels, len(T)),
            class_ids=None if class_ids is None else np.asarray(class_ids, dtype=np.uint16),
            radii=radius,
            fill_mode=rr.components.FillMode.Solid if solid else None,
        ),
        static=static,
    )


def log_axes(
    rec: RecorderLike,
    path: str,
    origins: np.ndarray,
    directions: np.ndarray,
    *,
    length: float = 0.1,
    color: ColorLike | None = None,
    labels: Sequence[str] | None = None,
    radius: float = 0.003,
    static: bool = False,
) -> None:
    """Arrows of a fixed length, e.g. joint axes.

    Args:
        origins: (A, 3) arrow tails.
        directions: (A, 3) arrow directions, any non-zero norm (normalised here).
        length: arrow length in metres.
        color: one RGB or (A, 3).
        labels: A strings.
    """
    if not rec.enabled:
        return
    origins = as_array(origins, (-1, 3), "origins")
    directions = as_array(directions, (len(origins), 3), "directions")
    norms = np.linalg.norm(directions, axis=-1, keepdims=True)
    vectors = length * directions / np.maximum(norms, 1e-12)
    rec.log(
        path,
        rr.Arrows3D(
            origins=origins, vectors=vectors, colors=as_colors(color), labels=as_labels(labels, len(origins)), radii=radius
        ),
        static=static,
    )


def log_pose_frames(
    rec: RecorderLike,
    path: str,
    T: np.ndarray,
    *,
    length: float = 0.05,
    labels: Sequence[str] | None = None,
    radius: float = 0.002,
    static: bool = False,
) -> None:
    """Coordinate-frame triads (x red, y green, z blue), e.g. candidate gripper poses.

    All frames go in one entity as 3B arrows, so hundreds of candidates stay one row per step.

    Args:
        T: (B, 4, 4) frame poses.
        length: axis length in metres.
        labels: B strings, drawn at each frame's x axis.
    """
    if not rec.enabled:
        return
    T = as_array(T, (-1, 4, 4), "T")
    B = len(T)
    origins = np.repeat(T[:, :3, 3], 3, axis=0)
    # Row (b, k) is column k of R_b: the k-th axis of frame b.
    vectors = length * np.swapaxes(T[:, :3, :3], 1, 2).reshape(3 * B, 3)
    arrow_labels = None
    if labels is not None:
        arrow_labels = [s for label in as_labels(labels, B) for s in (label, "", "")]
    rec.log(
        path,
        rr.Arrows3D(
            origins=origins,
            vectors=vectors,
            colors=np.tile(np.asarray(colors.AXIS_XYZ, dtype=np.uint8), (B, 1)),
            labels=arrow_labels,
            radii=radius,
        ),
        static=static,
    )


# Parallel-jaw outline in the tool-centre-point frame (Panda hand convention: approach along +z,
# fingers close along y). Finger length and stem length are drawing choices, not robot data.
_FINGER_LENGTH = 0.045
_STEM_LENGTH = 0.05


def log_grippers(
    rec: RecorderLike,
    path: str,
    T_world_tcp: np.ndarray,
    widths: np.ndarray,
    *,
    color: ColorLike | None = None,
    radius: float = 0.002,
    static: bool = False,
) -> None:
    """Parallel-jaw gripper outlines (a U with a stem), one per grasp.

    Args:
        T_world_tcp: (B, 4, 4) tool-centre-point poses; z is the approach direction, y the
            direction the fingers close along, the origin midway between the fingertips.
        widths: (B,) finger opening in metres.
        color: one RGB or (B, 3).
    """
    if not rec.enabled:
        return
    T = as_array(T_world_tcp, (-1, 4, 4), "T_world_tcp")
    half = 0.5 * as_array(widths, (len(T),), "widths")
    zeros = np.zeros_like(half)
    base = -_FINGER_LENGTH + zeros
    # (B, 4, 3) finger tip, finger base, other base, other tip; (B, 2, 3) palm to stem end.
    u = np.stack(
        [
            np.stack([zeros, half, zeros], -1),
            np.stack([zeros, half, base], -1),
            np.stack([zeros, -half, base], -1),
            np.stack([zeros, -half, zeros], -1),
        ],
        axis=1,
    )
    stem = np.stack([np.stack([zeros, zeros, base], -1), np.stack([zeros, zeros, base - _STEM_LENGTH], -1)], axis=1)
    u_world = transform_points(T, u)
    stem_world = transform_points(T, stem)
    strips = [s for b in range(len(T)) for s in (u_world[b], stem_world[b])]
    strip_colors = as_colors(color)
    if strip_colors is not None and strip_colors.ndim == 2:
        strip_colors = np.repeat(strip_colors, 2, axis=0)  # two strips per gripper
    rec.log(path, rr.LineStrips3D(strips, colors=strip_colors, radii=radius), static=static)


def log_line_strips(
    rec: RecorderLike,
    path: str,
    strips: np.ndarray | Sequence[np.ndarray],
    *,
    color: ColorLike | None = None,
    radius: float = 0.003,
    static: bool = False,
) -> None:
    """Polylines, e.g. a planned end-effector path.

    Args:
        strips: one (M, 3) polyline or a sequence of (M_i, 3) polylines.
        color: one RGB or one per strip.
    """
    if not rec.enabled:
        return
    if isinstance(strips, np.ndarray) and strips.ndim == 2:
        strips = [strips]
    strips = [as_array(s, (-1, 3), "strip") for s in strips]
    rec.log(path, rr.LineStrips3D(strips, colors=as_colors(color), radii=radius), static=static)


def log_mesh(
    rec: RecorderLike,
    path: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    color: ColorLike | None = None,
    normals: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
    static: bool = False,
) -> None:
    """A triangle mesh in `path`'s own frame (place it with `log_transform`).

    Args:
        vertices: (V, 3) positions, metres.
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
        color: one RGB for the whole mesh (multiplies `vertex_colors` when both are given).
        normals: (V, 3) vertex normals; without them the viewer draws the mesh unlit (flat colour).
        vertex_colors: (V, 3) RGB per vertex.
    """
    if not rec.enabled:
        return
    # float32 on the wire: meshes are logged once, but a robot's are 100k vertices.
    vertices = as_array(vertices, (-1, 3), "vertices").astype(np.float32)
    faces = np.asarray(faces, dtype=np.uint32)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3). Got {faces.shape}.")
    if normals is not None:
        normals = as_array(normals, (len(vertices), 3), "normals").astype(np.float32)
    if vertex_colors is not None:
        vertex_colors = np.asarray(vertex_colors, dtype=np.uint8)
        if vertex_colors.shape != (len(vertices), 3):
            raise ValueError(f"vertex_colors must be ({len(vertices)}, 3). Got {vertex_colors.shape}.")
    albedo = None if color is None else np.asarray(color, dtype=np.uint8).reshape(3)
    rec.log(
        path,
        rr.Mesh3D(vertex_positions=vertices, triangle_indices=faces, vertex_normals=normals,
                  vertex_colors=vertex_colors, albedo_factor=albedo),
        static=static,
    )
