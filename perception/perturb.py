"""Cloud perturbations for robustness checks: what a rendered cloud loses or gains after the fact.

- "occluding-edge": a straight edge in the image plane hides a contiguous 20 to 40 % of the cloud
  (the points beyond a line of random direction, at the quantile that removes the drawn fraction);
  the cloud is refilled to its size by repeating remaining points, as `flow6d generate` does.
- "stray-points": 2 % of the points (20 of 1024) are replaced by points drawn uniformly in the
  cloud's bounding box grown by half its size on every side: a mask that picked up pixels of
  the background, the table or a neighbour.

Sample i of a perturbed set draws from `make_rng("perturb", kind, seed, i)`, so a perturbed test
set is the same whatever order or batch size reads it.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from sim.seeding import make_rng

PERTURBATIONS: tuple[str, ...] = ("occluding-edge", "stray-points")


def occluding_edge(points: np.ndarray, rng: np.random.Generator, fraction: tuple[float, float] = (0.2, 0.4)
                   ) -> np.ndarray:
    """(N, 3) camera-frame cloud -> (N, 3) cloud with the points beyond a random straight image edge
    removed (a drawn fraction of them) and the rest repeated back to N points."""
    p = np.asarray(points)
    return p[occluding_edge_indices(p, rng, fraction)]


def occluding_edge_indices(points: np.ndarray, rng: np.random.Generator,
                           fraction: tuple[float, float] = (0.2, 0.4)) -> np.ndarray:
    """(N,) indices into the (N, 3) camera-frame cloud that `occluding_edge` keeps, in its order
    (the kept points, then repeats of them), for cutting per-point arrays alike."""
    p = np.asarray(points)
    f, angle = occluding_edge_draw(rng, fraction)
    # The edge is a line in the image: project onto the image-plane direction (x, y over depth).
    uv = p[:, :2] / np.maximum(p[:, 2:3], 1e-6)
    s = uv @ np.array([np.cos(angle), np.sin(angle)])
    keep = np.flatnonzero(s <= np.quantile(s, 1.0 - f))
    fill = rng.choice(keep, len(p) - len(keep), replace=True)
    return np.concatenate([keep, fill])


def occluding_edge_draw(rng: np.random.Generator, fraction: tuple[float, float] = (0.2, 0.4)) -> tuple[float, float]:
    """The random part of one occluding edge, in the order it is drawn: the hidden fraction of
    the cloud and the angle (rad) of the image direction toward the hidden side."""
    return float(rng.uniform(*fraction)), float(rng.uniform(-np.pi, np.pi))


def stray_points(points: np.ndarray, rng: np.random.Generator, fraction: float = 0.02) -> np.ndarray:
    """(N, 3) cloud -> (N, 3) cloud with `fraction` of its points replaced by uniform strays in its
    bounding box grown by half its size on every side."""
    p = np.array(points, copy=True)
    idx, strays = stray_replacement(p, rng, fraction)
    p[idx] = strays
    return p


def stray_replacement(points: np.ndarray, rng: np.random.Generator, fraction: float = 0.02
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The draw of `stray_points`: (count,) indices of the (N, 3) cloud's points to replace and
    (count, 3) strays to put there, in the cloud's dtype (count = round(fraction * N)). Per-point
    arrays (part labels) can then mark the replaced points as foreign."""
    p = np.asarray(points)
    lo, hi = p.min(0), p.max(0)
    pad = (hi - lo) / 2
    count = int(round(fraction * len(p)))
    idx = rng.choice(len(p), count, replace=False)
    return idx, rng.uniform(lo - pad, hi + pad, size=(count, 3)).astype(p.dtype)


def occluded_sample(sample: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """A copy of the sample whose cloud, and per-point part labels alike, `occluding_edge` cut."""
    sample = dict(sample)
    keep = occluding_edge_indices(np.asarray(sample["points"]), rng)
    for key in ("points", "part_labels"):
        if key in sample:
            sample[key] = np.asarray(sample[key])[keep]
    return sample


def with_strays(sample: Mapping[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """A copy of the sample with 2 % of its cloud replaced by strays (`stray_points`), their part
    labels (where the sample has them) set to -1, the label of a point off the object."""
    sample = dict(sample)
    points = np.array(sample["points"], copy=True)
    idx, strays = stray_replacement(points, rng)
    points[idx] = strays
    sample["points"] = points
    if "part_labels" in sample:
        labels = np.array(sample["part_labels"], copy=True)
        labels[idx] = -1
        sample["part_labels"] = labels
    return sample


def perturb(points: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
    if kind == "occluding-edge":
        return occluding_edge(points, rng)
    if kind == "stray-points":
        return stray_points(points, rng)
    raise ValueError(f"perturbation must be one of {PERTURBATIONS}. Got {kind!r}.")


class PerturbedSamples(Sequence):
    """A dataset whose samples' clouds pass through `perturb(kind)`; everything else unchanged."""

    def __init__(self, samples: Sequence[Mapping[str, Any]], kind: str, seed: int = 0):
        if kind not in PERTURBATIONS:
            raise ValueError(f"--perturb must be one of {PERTURBATIONS}. Got {kind!r}.")
        self.samples, self.kind, self.seed = samples, kind, int(seed)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i):  # type: ignore[override]
        sample = dict(self.samples[i])
        sample["points"] = perturb(np.asarray(sample["points"]), self.kind, make_rng("perturb", self.kind, self.seed, int(i)))
        return sample


__all__ = ["PERTURBATIONS", "PerturbedSamples", "occluding_edge", "occluding_edge_draw", "occluding_edge_indices", "occluded_sample", "stray_points", "stray_replacement", "with_strays", "perturb"]
