"""Depth-noise model of a structured-light / active-stereo sensor such as the D435.

Applied in this order to a clean metric depth image, all draws from an RNG passed in:

1. Correlated multiplicative warp: z *= 1 + s * U(g), where g is an (H/c, W/c) grid of standard
   normals bilinearly upsampled (U) to full size. Models the low-frequency scale errors of
   stereo calibration; `correlated_scale` = s, `correlated_cell` = c pixels.
2. Per-pixel axial noise growing with the square of depth, as stereo disparity noise does:
   z += N(0, (axial_coeff * z^2)^2).
3. Edge dropout: pixels next to a depth discontinuity larger than `edge_threshold` metres are
   dropped (set to 0) with probability `edge_dropout`, as stereo matching fails at occlusion edges.
4. Random dropout of a fraction `pixel_dropout` of the remaining pixels.

`DepthNoiseConfig(enabled=False)` returns the input unchanged.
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
    """(H, W) field of unit-variance-ish noise correlated over about `cell` pixels."""
    h, w = shape
    gh, gw = h // cell + 2, w // cell + 2
    grid = rng.standard_normal((gh, gw))
    ys = np.arange(h) / cell
    xs = np.arange(w) / cell
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    top = grid[y0][:, x0] * (1 - fx) + grid[y0][:, x0 + 1] * fx
    bottom = grid[y0 + 1][:, x0] * (1 - fx) + grid[y0 + 1][:, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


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
    depth = np.asarray(depth, dtype=np.float32)
    valid = depth > 0
    edges = depth_edges(depth, config.edge_threshold)
    z = depth.astype(np.float64)
    z = z * (1 + config.correlated_scale * _smooth_field(depth.shape, config.correlated_cell, rng))
    z = z + rng.standard_normal(depth.shape) * config.axial_coeff * z**2
    drop = (edges & (rng.random(depth.shape) < config.edge_dropout)) | (rng.random(depth.shape) < config.pixel_dropout)
    keep = valid & ~drop & (z > 0)
    return np.where(keep, z, 0.0).astype(np.float32)
