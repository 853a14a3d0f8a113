"""Camera logging helpers: an OpenCV pinhole, its depth and segmentation images, part colours."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from recording import colors
from recording._args import as_array
from recording.recorder import RecorderLike


def log_pinhole(
    rec: RecorderLike,
    path: str,
    intrinsics: np.ndarray,
    T_parent_cam: np.ndarray,
    resolution: tuple[int, int],
    *,
    image_plane_distance: float = 0.1,
) -> None:
    """An OpenCV camera (x right, y down, z forward) at `T_parent_cam` with pinhole `intrinsics`.

    Images logged to children of `path` then appear in the camera's image plane.

    Args:
        intrinsics: (3, 3) K matrix, pixels.
        T_parent_cam: (4, 4) camera pose in the parent entity's frame.
        resolution: (width, height) in pixels.
        image_plane_distance: frustum depth drawn in 3D views, metres.
    """
    if not rec.enabled:
        return
    K = as_array(intrinsics, (3, 3), "intrinsics")
    T = as_array(T_parent_cam, (4, 4), "T_parent_cam")
    rec.log(
        path,
        rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
        rr.Pinhole(
            image_from_camera=K,
            resolution=[int(resolution[0]), int(resolution[1])],
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=image_plane_distance,
        ),
    )


# uint16 millimetres reach 65.535 m, far beyond any of our cameras' far planes.
_MAX_MM = np.iinfo(np.uint16).max


def log_depth(rec: RecorderLike, path: str, depth: np.ndarray, *, millimetres: bool = False) -> None:
    """A metric depth image; non-finite or non-positive pixels show as missing.

    Args:
        depth: (H, W) z-depth in metres.
        millimetres: store uint16 millimetres instead of float32 metres. Noisy float depth barely
            compresses (1.2 MB a 640x480 frame), millimetres do (about 0.25 MB), which matters when
            an episode logs every re-observation; the viewer shows metres either way.
    """
    if not rec.enabled:
        return
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W). Got {depth.shape}.")
    # rerun reads 0 as "no measurement"; NaN/inf from dropout would poison the colormap range.
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if millimetres:
        mm = np.clip(np.rint(depth * 1000.0), 0, _MAX_MM).astype(np.uint16)
        rec.log(path, rr.DepthImage(mm, meter=1000.0))
    else:
        rec.log(path, rr.DepthImage(depth, meter=1.0))


def log_segmentation(rec: RecorderLike, path: str, labels: np.ndarray) -> None:
    """A per-pixel part segmentation, coloured by the part annotation context.

    Args:
        labels: (H, W) integer part index per pixel, negative for background.
    """
    if not rec.enabled:
        return
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ValueError(f"segmentation must be (H, W). Got {labels.shape}.")
    rec.log(path, rr.SegmentationImage(part_class_ids(labels)))


def part_class_ids(labels: np.ndarray) -> np.ndarray:
    """Part indices -> annotation class ids: part p is id p + 1, background (negative) is 0.

    Id 0 is kept for background because rerun draws class 0 of a segmentation image as empty.
    """
    labels = np.asarray(labels)
    return np.where(labels >= 0, labels + 1, 0).astype(np.uint16)


def log_part_annotations(rec: RecorderLike, path: str, part_names: Sequence[str]) -> None:
    """Names and colours for part class ids (see `part_class_ids`) under entity `path`.

    Logged on the current time, not static, so a recording that mixes categories keeps the right
    part names per sample.
    """
    if not rec.enabled:
        return
    infos = [(0, "background", colors.BACKGROUND)]
    infos += [(p + 1, str(name), colors.part_color(p)) for p, name in enumerate(part_names)]
    rec.log(path, rr.AnnotationContext(infos))
