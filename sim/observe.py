"""The one observation pipeline: a rendered frame -> one object's points, as a sensor and a mask
network would give them.

Dataset generation (`sim.sampling`) and the grasping episodes (`grasping.observation`) both call
`observe_object`, so what the robot sees is what the models were trained on:

1. The object's exact visible mask from the simulator's per-object ids.
2. The instance-mask error model (`sim.masks`), when enabled: the mask may gain pixels of
   neighbours and the table (foreign points) and lose boundary pixels.
3. The depth-noise model (`sim.noise`) on the mask's region of interest (its bounding box plus a
   margin, the only pixels that become points; the margin lets edge dropout see the silhouette).
4. Back-projection of the masked pixels with valid depth; each point keeps its part index, or -1
   when it does not lie on the object.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.camera import RenderResult, backproject
from sim.masks import MaskErrorConfig, corrupt_mask
from sim.noise import DepthNoiseConfig, apply_depth_noise


@dataclass(frozen=True)
class ObservationConfig:
    """How a frame becomes an object's points: depth noise, mask errors, the ROI margin."""

    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    mask_errors: MaskErrorConfig = field(default_factory=MaskErrorConfig)
    roi_margin: int = 3


@dataclass(frozen=True)
class ObjectView:
    """One object's share of one frame.

    Attributes:
        points: (M, 3) float64 camera-frame points of the (corrupted) mask with valid noisy depth.
        pixels: (M, 2) int64 (row, column) of each point.
        part_labels: (M,) int64 part index of each point; -1 where the pixel is not on the object.
        mask: (H, W) bool the instance mask as the estimator gets it (after mask errors).
        true_mask: (H, W) bool the object's exact visible pixels.
        depth: (H, W) float32 the frame's depth with the noise model applied inside `roi`.
        roi: (rows, cols) slices of the region that got noise, or None when the mask is empty.
    """

    points: np.ndarray
    pixels: np.ndarray
    part_labels: np.ndarray
    mask: np.ndarray
    true_mask: np.ndarray
    depth: np.ndarray
    roi: tuple[slice, slice] | None

    @property
    def num_points(self) -> int:
        return int(len(self.points))

    @property
    def foreign_fraction(self) -> float:
        """Fraction of the points that are not on the object (0 for an exact mask)."""
        return float(np.mean(self.part_labels < 0)) if len(self.part_labels) else 0.0


def mask_roi(mask: np.ndarray, margin: int = 3) -> tuple[slice, slice] | None:
    """Row and column slices of the bounding box of `mask` (H, W) grown by `margin` pixels.

    The margin keeps the pixels just outside the object, which edge dropout needs to see the
    depth jump at the silhouette. None when the mask is empty.
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (slice(max(rows[0] - margin, 0), min(rows[-1] + margin + 1, h)),
            slice(max(cols[0] - margin, 0), min(cols[-1] + margin + 1, w)))


def part_segmentation(render: RenderResult, body_id: int, part_links: tuple[int, ...]) -> np.ndarray:
    """(H, W) int32 part index per pixel of the object `body_id`, -1 elsewhere."""
    seg = np.full(render.seg_body.shape, -1, dtype=np.int32)
    on_object = render.seg_body == body_id
    for p, link in enumerate(part_links):
        seg[on_object & (render.seg_link == link)] = p
    return seg


def observe_object(render: RenderResult, body_id: int, part_links: tuple[int, ...], K: np.ndarray,
                   rng: np.random.Generator, config: ObservationConfig = ObservationConfig()) -> ObjectView:
    """Object `body_id`'s points in `render` through the pipeline of the module docstring.

    Args:
        render: the frame (depth, per-pixel body and link ids).
        body_id: the object's PyBullet body.
        part_links: (P,) PyBullet link index of each part (-1 the base), as `ObjectBody.part_links`.
        K: (3, 3) camera matrix.
        rng: draws the mask errors, then the depth noise.
        config: noise and mask-error models.
    """
    true_mask = render.seg_body == body_id
    mask = corrupt_mask(true_mask, config.mask_errors, rng) if config.mask_errors.enabled else true_mask
    depth = render.depth
    roi = mask_roi(mask, config.roi_margin)
    if roi is None:
        empty = np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
        return ObjectView(*empty, mask=mask, true_mask=true_mask, depth=depth, roi=None)
    depth_roi = apply_depth_noise(depth[roi], config.noise, rng)
    offset = np.array([roi[0].start, roi[1].start])
    K_roi = np.asarray(K, dtype=np.float64).copy()
    K_roi[0, 2] -= offset[1]
    K_roi[1, 2] -= offset[0]
    points, pixels = backproject(depth_roi, K_roi, mask[roi])
    pixels += offset
    # Link index -> part index as a lookup table (link -1, the base, sits at slot 0).
    links = np.asarray(part_links)
    lookup = np.zeros(links.max() + 2, dtype=np.int64)
    lookup[links + 1] = np.arange(len(links))
    r, c = pixels[:, 0], pixels[:, 1]
    on_object = true_mask[r, c]
    labels = np.where(on_object, lookup[np.clip(render.seg_link[r, c], -1, links.max()) + 1], -1)
    noisy = depth.copy()
    noisy[roi] = depth_roi
    return ObjectView(points, pixels, labels, mask, true_mask, noisy, roi)


def visible_fraction(visible_pixels: int, unoccluded_pixels: int) -> float:
    """BOP's visib_fract: visible pixels over the pixels of the object rendered alone (0 if none)."""
    return float(min(visible_pixels / unoccluded_pixels, 1.0)) if unoccluded_pixels > 0 else 0.0


__all__ = ["ObservationConfig", "ObjectView", "observe_object", "mask_roi", "part_segmentation",
           "visible_fraction"]
