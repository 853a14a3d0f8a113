"""Instance-mask error model: what an instance-segmentation network gets wrong at the silhouette.

The simulator's per-object ids give the exact mask of an object's visible pixels. Real masks
(Mask R-CNN and its successors) are wrong in a few recurring ways, applied here in this order,
all draws from an RNG passed in:

1. Boundary shift: the whole silhouette grows (dilation) or shrinks (erosion) by r pixels,
   r uniform in [boundary_px_min, boundary_px_max]; r = 0 leaves it.
2. Bleeding: with probability `bleed_probability` the mask spills by b pixels, b uniform in
   [bleed_px_min, bleed_px_max], onto whatever lies beyond one side of the silhouette (a
   neighbour, the table): the dilation ring is kept only in a half-plane facing a random
   direction, as a mask leaks along one low-contrast edge rather than all round.
3. Stray blobs: n discs (n uniform in [0, max_blobs]) of radius up to `blob_radius_px` pixels,
   centred anywhere within `blob_margin_px` of the mask's bounding box, join the mask.

Pixel sizes are those of an object `reference_px` pixels across (the square root of its mask
area); a mask network's errors scale with the object, so every size is multiplied by
sqrt(area) / reference_px, clipped to [min_scale, max_scale], and rounded stochastically (a
1.4 px shift is 1 px or 2 px with probabilities 0.6 and 0.4).

Pixels the corrupted mask gains may belong to other objects or to the table: they become foreign
points in the object's cloud, which the estimator has to cope with. `MaskErrorConfig()` is
disabled: the exact mask.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class MaskErrorConfig:
    """Parameters of the mask-error model (pixels at 640 x 480); see the module docstring."""

    enabled: bool = False
    boundary_px_min: float = -2.0
    boundary_px_max: float = 2.0
    bleed_probability: float = 0.5
    bleed_px_min: float = 2.0
    bleed_px_max: float = 6.0
    max_blobs: int = 3
    blob_radius_px: float = 3.0
    blob_margin_px: int = 25
    reference_px: float = 100.0
    min_scale: float = 0.25
    max_scale: float = 2.0

    def __post_init__(self) -> None:
        if self.boundary_px_min > self.boundary_px_max or self.bleed_px_min > self.bleed_px_max:
            raise ValueError(f"mask-error ranges need min <= max. Got boundary "
                             f"({self.boundary_px_min}, {self.boundary_px_max}), bleed "
                             f"({self.bleed_px_min}, {self.bleed_px_max}).")
        if not 0.0 <= self.bleed_probability <= 1.0:
            raise ValueError(f"bleed_probability must be in [0, 1]. Got {self.bleed_probability}.")
        if min(self.bleed_px_min, self.max_blobs, self.blob_radius_px, self.blob_margin_px) < 0:
            raise ValueError("bleed_px_min, max_blobs, blob_radius_px and blob_margin_px must be >= 0.")
        if not 0 < self.min_scale <= self.max_scale or self.reference_px <= 0:
            raise ValueError(f"need reference_px > 0 and 0 < min_scale <= max_scale. Got {self.reference_px}, "
                             f"{self.min_scale}, {self.max_scale}.")

    @property
    def max_reach_px(self) -> int:
        """The farthest any error reaches beyond the exact mask's bounding box, in pixels."""
        reach = max(self.boundary_px_max, self.bleed_px_max, self.blob_margin_px + self.blob_radius_px)
        return int(np.ceil(reach * self.max_scale)) + 1


def _disk(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius * radius


def grow_mask(mask: np.ndarray, radius: int) -> np.ndarray:
    """Dilate (radius > 0) or erode (radius < 0) a boolean mask by a disc of |radius| pixels."""
    if radius == 0:
        return mask
    if radius > 0:
        return ndimage.binary_dilation(mask, structure=_disk(radius))
    return ndimage.binary_erosion(mask, structure=_disk(-radius))


def _round(value: float, rng: np.random.Generator) -> int:
    """Stochastic rounding: floor(value) plus one with probability frac(value)."""
    low = np.floor(value)
    return int(low + (rng.uniform() < value - low))


def corrupt_mask(mask: np.ndarray, config: MaskErrorConfig, rng: np.random.Generator) -> np.ndarray:
    """A copy of the (H, W) bool instance mask with the errors of `config` (see the module docstring).

    An empty mask stays empty (an object nobody sees has no mask to corrupt); the result may be
    empty when erosion removes a thin silhouette. The work runs on a window around the mask, the
    only pixels any error can reach.
    """
    mask = np.asarray(mask, dtype=bool)
    out = mask.copy()
    if not config.enabled or not mask.any():
        return out
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    scale = float(np.clip(np.sqrt(len(rows)) / config.reference_px, config.min_scale, config.max_scale))
    pad = config.max_reach_px
    window = (slice(max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)),
              slice(max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)))
    win = mask[window]
    rows, cols = rows - window[0].start, cols - window[1].start
    shift = rng.uniform(config.boundary_px_min, config.boundary_px_max) * scale
    result = grow_mask(win, int(np.sign(shift)) * _round(abs(shift), rng))
    if rng.uniform() < config.bleed_probability:
        ring = grow_mask(win, _round(rng.uniform(config.bleed_px_min, config.bleed_px_max) * scale, rng)) & ~win
        angle = rng.uniform(-np.pi, np.pi)
        rr, cc = np.mgrid[0:win.shape[0], 0:win.shape[1]]
        side = (rr - rows.mean()) * np.sin(angle) + (cc - cols.mean()) * np.cos(angle) > 0
        result = result | (ring & side)
    n_blobs = int(rng.integers(0, config.max_blobs + 1))
    if n_blobs:
        m = _round(config.blob_margin_px * scale, rng)
        hw, ww = win.shape
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m, hw - 1)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m, ww - 1)
        for _ in range(n_blobs):
            r, c = int(rng.integers(r0, r1 + 1)), int(rng.integers(c0, c1 + 1))
            rad = max(_round(rng.uniform(0.5, config.blob_radius_px) * scale, rng), 1)
            disk = _disk(rad)
            ra, rb = max(r - rad, 0), min(r + rad + 1, hw)
            ca, cb = max(c - rad, 0), min(c + rad + 1, ww)
            result[ra:rb, ca:cb] |= disk[ra - (r - rad):rb - (r - rad), ca - (c - rad):cb - (c - rad)]
    out[window] = result
    return out


__all__ = ["MaskErrorConfig", "corrupt_mask", "grow_mask"]
