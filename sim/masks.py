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
3. Stray blobs: n discs (n uniform in [0, max_blobs]) of radius 1 to `blob_radius_px` pixels,
   centred anywhere within `blob_margin_px` of the mask's bounding box, join the mask.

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
    boundary_px_min: int = -2
    boundary_px_max: int = 3
    bleed_probability: float = 0.5
    bleed_px_min: int = 2
    bleed_px_max: int = 8
    max_blobs: int = 3
    blob_radius_px: int = 4
    blob_margin_px: int = 25

    def __post_init__(self) -> None:
        if self.boundary_px_min > self.boundary_px_max or self.bleed_px_min > self.bleed_px_max:
            raise ValueError(f"mask-error ranges need min <= max. Got boundary "
                             f"({self.boundary_px_min}, {self.boundary_px_max}), bleed "
                             f"({self.bleed_px_min}, {self.bleed_px_max}).")
        if not 0.0 <= self.bleed_probability <= 1.0:
            raise ValueError(f"bleed_probability must be in [0, 1]. Got {self.bleed_probability}.")
        if min(self.bleed_px_min, self.max_blobs, self.blob_radius_px, self.blob_margin_px) < 0:
            raise ValueError("bleed_px_min, max_blobs, blob_radius_px and blob_margin_px must be >= 0.")


def _disk(radius: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1)
    return (r[:, None] ** 2 + r[None, :] ** 2) <= radius * radius


def _grow(mask: np.ndarray, radius: int) -> np.ndarray:
    """Dilate (radius > 0) or erode (radius < 0) a boolean mask by a disc of |radius| pixels."""
    if radius == 0:
        return mask
    if radius > 0:
        return ndimage.binary_dilation(mask, structure=_disk(radius))
    return ndimage.binary_erosion(mask, structure=_disk(-radius))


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
    pad = max(config.boundary_px_max, config.bleed_px_max, config.blob_margin_px + config.blob_radius_px) + 1
    window = (slice(max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)),
              slice(max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)))
    win = mask[window]
    r_off, c_off = window[0].start, window[1].start
    rows, cols = rows - r_off, cols - c_off
    result = _grow(win, int(rng.integers(config.boundary_px_min, config.boundary_px_max + 1)))
    if rng.uniform() < config.bleed_probability:
        ring = _grow(win, int(rng.integers(config.bleed_px_min, config.bleed_px_max + 1))) & ~win
        angle = rng.uniform(-np.pi, np.pi)
        rr, cc = np.mgrid[0:win.shape[0], 0:win.shape[1]]
        side = (rr - rows.mean()) * np.sin(angle) + (cc - cols.mean()) * np.cos(angle) > 0
        result = result | (ring & side)
    n_blobs = int(rng.integers(0, config.max_blobs + 1))
    if n_blobs:
        m = config.blob_margin_px
        hw, ww = win.shape
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m, hw - 1)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m, ww - 1)
        for _ in range(n_blobs):
            r, c = int(rng.integers(r0, r1 + 1)), int(rng.integers(c0, c1 + 1))
            rad = int(rng.integers(1, max(config.blob_radius_px, 1) + 1))
            disk = _disk(rad)
            ra, rb = max(r - rad, 0), min(r + rad + 1, hw)
            ca, cb = max(c - rad, 0), min(c + rad + 1, ww)
            result[ra:rb, ca:cb] |= disk[ra - (r - rad):rb - (r - rad), ca - (c - rad):cb - (c - rad)]
    out[window] = result
    return out


__all__ = ["MaskErrorConfig", "corrupt_mask"]
