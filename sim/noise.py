"""Depth-noise model of a structured-light / active-stereo sensor such as the D435.

Applied in this order to a clean metric depth image, all draws from an RNG passed in:

1. Correlated multiplicative warp: z *= 1 + s * U(g), where g is an (H/c, W/c) grid of standard
   normals bilinearly upsampled (U) to full size. Models the low-frequency scale errors of
   stereo calibration; `correlated_scale` = s, `correlated_cell` = c pixels.
2. Per-pixel axial noise growing with the square of depth, as stereo disparity noise does:
   z += N(0, (axial_coeff * z^2)^2).
3. Edge dropout: pixels next to a depth discontinuity larger than `edge_threshold` metres are
   dropped (set to 0) with probability `edge_dropout`, as stereo matching fails at occlusion edges.
4. Random dropout: every other pixel is dropped with probability `pixel_dropout`.

`DepthNoiseConfig(enabled=False)` returns the input unchanged. Dataset generation applies the model
to the object's region of interest only (its mask's bounding box plus a margin), the only pixels
that become points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoiseConfig:
    enabled: bool = True
    correlated_scale: float = 0.004
    correlated_cell: int = 32
    axial_coeff: float = 0.0015
    edge_threshold: float = 0.02
    edge_dropout: float = 0.5
    pixel_dropout: float = 0.005

    def __post_init__(self) -> None:
        for name in ("correlated_scale", "axial_coeff", "edge_threshold"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0. Got {getattr(self, name)}.")
        for name in ("edge_dropout", "pixel_dropout"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1]. Got {getattr(self, name)}.")
        if self.correlated_cell < 1:
            raise ValueError(f"correlated_cell must be >= 1. Got {self.correlated_cell}.")


def _smooth_field(shape: tuple[int, int], cell: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float32 noise correlated over about `cell` pixels (bilinear upsampling of a grid).

    Bilinear upsampling is separable: rows first on the small grid, then columns at full size.
    Plain element-wise numpy on purpose: a BLAS matrix product here would wake OpenBLAS's
    spinning threads on every frame.
    """
    h, w = shape
    grid = rng.standard_normal((h // cell + 2, w // cell + 2), dtype=np.float32)
    ys, xs = np.arange(h, dtype=np.float32) / cell, np.arange(w, dtype=np.float32) / cell
    y0, x0 = ys.astype(np.int64), xs.astype(np.int64)
    fy, fx = (ys - y0)[:, None], xs - x0
    rows = grid[y0] * (1 - fy) + grid[y0 + 1] * fy  # (H, grid width)
    return rows[:, x0] * (1 - fx) + rows[:, x0 + 1] * fx


def depth_edges(depth: np.ndarray, threshold: float) -> np.ndarray:
    """(H, W) bool: pixels whose 4-neighbourhood spans a depth jump above `threshold` metres.

    Invalid pixels (0) count as infinitely far, so silhouettes against empty space are edges too.
    """
    z = np.where(depth > 0, depth, np.inf)
    edge = np.zeros(depth.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        dy = np.abs(np.diff(z, axis=0)) > threshold
        dx = np.abs(np.diff(z, axis=1)) > threshold
    edge[1:] |= dy
    edge[:-1] |= dy
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    return edge & (depth > 0)


def apply_depth_noise(depth: np.ndarray, config: DepthNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Noisy copy of (H, W) metric depth (0 = invalid stays invalid). See the module docstring."""
    if not config.enabled:
        return depth
    # float32 throughout: this runs on every 640 x 480 frame and must stay cheap next to rendering.
    z = np.asarray(depth, dtype=np.float32)
    valid = z > 0
    edges = depth_edges(z, config.edge_threshold)
    scale = 1 + np.float32(config.correlated_scale) * _smooth_field(z.shape, config.correlated_cell, rng)
    noisy = z * scale + rng.standard_normal(z.shape, dtype=np.float32) * (np.float32(config.axial_coeff) * z * z)
    # One uniform draw per pixel decides both kinds of dropout (edge pixels use the edge rate).
    u = rng.random(z.shape, dtype=np.float32)
    drop = u < np.where(edges, np.float32(config.edge_dropout), np.float32(config.pixel_dropout))
    keep = valid & ~drop & (noisy > 0)
    return np.where(keep, noisy, np.float32(0.0))
