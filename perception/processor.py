"""Data pipeline: raw clouds -> fixed-size, centred, working-frame clouds with grouping indices.

Farthest point sampling and kNN grouping run here, once per cloud (`perception/neighbours.py`,
compiled loops). A rigid motion of
the cloud (the stage-2 canonicalization) changes neither FPS order nor neighbour sets, so the
same index tensors serve both encoder passes, and training never groups inside its step.

Everything here is numpy; `to_torch` moves a prepared batch to tensors on a device.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import torch

from perception.config import EncoderConfig
from perception.frames import flip_reference, symmetry_reference, work_rotation
from perception.geometry import canonical_symmetric_rotation, symmetry_code
from perception.joints import KinematicTree, joint_targets
from perception.neighbours import kth_nearest_distance, two_level_grouping
from perception.thread_pools import thread_pool
from sim.categories import get_category
from sim.categories.spec import unit_hint

MIN_POINTS = 32


def symmetry_order(category: str, handle_visible: bool = True) -> int:
    """The symmetry code (`perception.geometry.symmetry_code`) of one observation: the rotational
    symmetry about z (0 continuous, n >= 1 n-fold, 1 none) plus FLIP where upside down looks the same.

    From the category's spec in `sim.categories` (bottle, bowl, can: continuous; mug: continuous
    when its handle is out of view; box: 2-fold; can and box: flip).
    """
    spec = get_category(category)
    return symmetry_code(spec.symmetry_order(bool(handle_visible)), spec.flip_symmetric)


def check_points(points: np.ndarray) -> np.ndarray:
    """Validate one cloud (N, 3); raise ValueError with a one-line reason."""
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, 3) or (B, N, 3). Got {tuple(p.shape)}.")
    if p.shape[0] == 0:
        raise ValueError("the point cloud is empty: no points to estimate a pose from.")
    if p.shape[0] < MIN_POINTS:
        raise ValueError(f"the point cloud has {p.shape[0]} points; at least {MIN_POINTS} are needed.")
    if not np.all(np.isfinite(p)):
        bad = int((~np.isfinite(p)).any(axis=-1).sum())
        raise ValueError(f"the point cloud contains NaN or infinite coordinates ({bad} of {p.shape[0]} points).")
    # Degenerate clouds: every pose explains them equally, so an estimate would be noise. Planar
    # clouds (one face of a box) are fine; a point or a line is not.
    q = p.astype(np.float64)
    c = q - q.mean(0)
    # The singular values of the centred cloud, from its 3 x 3 scatter matrix (an SVD of the
    # (N, 3) cloud gives the same values and costs more).
    s = np.sqrt(np.clip(np.linalg.eigvalsh(c.T @ c), 0.0, None))[::-1]
    scale = max(float(np.abs(q).max()), 1e-12)
    if s[0] <= 1e-9 * scale * np.sqrt(len(q)):
        raise ValueError(f"the point cloud is degenerate: all {p.shape[0]} points are the same point.")
    if s[1] <= 1e-6 * s[0]:
        raise ValueError(f"the point cloud is degenerate: all {p.shape[0]} points lie on one line.")
    return p


# A cloud's extent this far outside the category's size range is in the wrong unit (a partial
# view spans less than the whole object, and stray mask pixels more, hence the wide margins).
EXTENT_TOO_LARGE = 10.0
EXTENT_TOO_SMALL = 1.0 / 20.0


def cloud_extent(points: np.ndarray) -> float:
    """Diagonal (metres, if the points are) of the box of the 1st to 99th percentile per axis of
    a (N, 3) cloud: its size, robust to a few stray points."""
    lo, hi = _percentiles(np.asarray(points, dtype=np.float64), 1.0, 99.0)
    return float(np.linalg.norm(hi - lo))


def _percentiles(x: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """The `lo` and `hi` percentiles (0 to 100) of each column of (N, D) `x`, linear
    interpolation between order statistics as `np.percentile` does by default, from one partial
    sort of the four order statistics it needs."""
    n = x.shape[0]
    ranks = [(n - 1) * q / 100.0 for q in (lo, hi)]
    below = [int(np.floor(r)) for r in ranks]
    kth = sorted({k for b in below for k in (b, min(b + 1, n - 1))})
    part = np.partition(x, kth, axis=0)
    out = []
    for r, b in zip(ranks, below):
        a, c = part[b], part[min(b + 1, n - 1)]
        out.append(a + (c - a) * (r - b))
    return out[0], out[1]


def check_extent(points: np.ndarray, category: str) -> None:
    """Raise a one-line ValueError with a unit hint when the size of a (N, 3) cloud is off by an
    order of magnitude or more for `category` (its `size_m` in `sim.categories`)."""
    spec = get_category(category)
    lo, hi = spec.size_m
    extent = cloud_extent(points)
    if lo <= extent * (1 / EXTENT_TOO_SMALL) and extent <= hi * EXTENT_TOO_LARGE:
        return
    unit = unit_hint(extent, lo, hi, EXTENT_TOO_SMALL)
    guess = f"; it looks like {unit}" if unit else ""
    raise ValueError(f"the point cloud spans {extent:.4g} m but a {category} spans {lo:g} to {hi:g} m{guess}: "
                     "points must be in metres (camera frame).")


def resample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly n points: a random subset, or all points plus random repeats when too few."""
    N = points.shape[0]
    if N >= n:
        idx = rng.choice(N, n, replace=False)
    else:
        idx = np.concatenate([rng.permutation(N), rng.choice(N, n - N, replace=True)])
    return points[idx]


@dataclass
class Grouping:
    """Index tensors of the two set-abstraction levels for one cloud.

    Attributes:
        idx1: (S1,) FPS centroids among the N points.
        nbr1: (S1, k1) neighbours (indices into the N points) of each SA1 centroid.
        idx2: (S2,) FPS centroids among the S1 centroids.
        nbr2: (S2, k2) neighbours (indices into the S1 centroids) of each SA2 centroid.
    """

    idx1: np.ndarray
    nbr1: np.ndarray
    idx2: np.ndarray
    nbr2: np.ndarray


def compute_grouping(points: np.ndarray, cfg: EncoderConfig) -> Grouping:
    """Exact FPS (start at point 0, so deterministic given the point order) and kNN for both levels.

    Exact, not approximate FPS (fpsample's bucket and kd-line variants are neither exact nor
    invariant to a rotation of the cloud); `perception.neighbours` gives the same indices as
    `fpsample.fps_sampling(points, n, start_idx=0)`.
    """
    return Grouping(*two_level_grouping(points, cfg.sa1_centroids, cfg.sa1_neighbors, cfg.sa2_centroids, cfg.sa2_neighbors))


def above_support(points_cam: np.ndarray, T_world_cam: np.ndarray, margin: float) -> np.ndarray:
    """The points of (N, 3) higher than `margin` above the world plane z = 0; all of them when
    fewer than MIN_POINTS would remain (an object seen edge-on must not vanish)."""
    z = points_cam @ T_world_cam[2, :3] + T_world_cam[2, 3]
    keep = z > margin
    return points_cam[keep] if keep.sum() >= MIN_POINTS else points_cam


# `drop_isolated`: distances are measured to the first OUTLIER_REFERENCE points of the resampled
# (randomly ordered) cloud, a quarter of it, which costs a quarter of an all-pairs kNN and still
# spaces the references a few millimetres apart on an object's surface.
OUTLIER_REFERENCE = 256
OUTLIER_NEIGHBOURS = 2


def isolation(points: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N,) distance from each point to its OUTLIER_NEIGHBOURS-th nearest among the
    first OUTLIER_REFERENCE points (the second nearest, so a reference point's zero distance to
    itself does not count)."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    ref = p[:OUTLIER_REFERENCE]
    return kth_nearest_distance(p, ref, min(OUTLIER_NEIGHBOURS, len(ref)))


def drop_isolated(points: np.ndarray, factor: float, rng: np.random.Generator) -> np.ndarray:
    """(N, 3) randomly ordered cloud -> (N, 3): the points whose `isolation` exceeds `factor` times
    its median replaced by random repeats of the others (the cloud keeps its size, as the encoder
    needs). Unchanged when nothing is isolated or fewer than MIN_POINTS would remain."""
    dist = isolation(points)
    keep = np.flatnonzero(dist <= factor * np.median(dist))
    if len(keep) == len(points) or len(keep) < MIN_POINTS:
        return points
    fill = rng.choice(keep, len(points) - len(keep), replace=True)
    return points[np.concatenate([keep, fill])]


def supported_points(points_cam: np.ndarray, T_world_cam: np.ndarray | None, cfg: EncoderConfig,
                     checked: bool = False) -> np.ndarray:
    """The start of `prepare_points`, which draws nothing: the checked cloud as float64, without
    the points on the support plane (`cfg.support_margin`). A caller preparing several
    resamplings of one cloud runs it once (an episode's view of a cabinet holds about 100,000 points)."""
    p = (points_cam if checked else check_points(points_cam)).astype(np.float64)
    if cfg.support_margin > 0 and T_world_cam is not None:
        p = above_support(p, np.asarray(T_world_cam, dtype=np.float64), cfg.support_margin)
    return p


def prepare_points(points_cam: np.ndarray, T_world_cam: np.ndarray | None, frame: str, cfg: EncoderConfig,
                   rng: np.random.Generator, checked: bool = False, R_work_cam: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """`prepare_cloud` without the grouping: `supported_points`, then `sample_supported`, the
    part that draws from `rng`."""
    return sample_supported(supported_points(points_cam, T_world_cam, cfg, checked), T_world_cam, frame, cfg, rng, R_work_cam)


def sample_supported(points: np.ndarray, T_world_cam: np.ndarray | None, frame: str, cfg: EncoderConfig,
                     rng: np.random.Generator, R_work_cam: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """One resampling of `supported_points`' output (a caller preparing several resamplings of
    one cloud cuts it once): `cfg.num_points` of them, isolated points replaced, centred and
    turned into the working frame.

    Returns points (n, 3) float32, centroid (3,) float64 and R_work_cam (3, 3) float64, as
    `prepare_cloud` does.
    """
    p = resample(points, cfg.num_points, rng)
    if cfg.outlier_factor > 0:
        p = drop_isolated(p, cfg.outlier_factor, rng)
    centroid = p.mean(0)
    R_wc = R_work_cam if R_work_cam is not None else \
        work_rotation(frame, None if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64))
    pw = ((p - centroid) @ R_wc.T).astype(np.float32)
    return {"points": pw, "centroid": centroid, "R_work_cam": R_wc}


def prepare_cloud(points_cam: np.ndarray, T_world_cam: np.ndarray | None, frame: str, cfg: EncoderConfig,
                  rng: np.random.Generator, checked: bool = False, R_work_cam: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """One camera-frame cloud -> network input.

    `checked`: the caller has already run `check_points` on it; `R_work_cam`: the caller has
    computed `frames.work_rotation(frame, T_world_cam)` (the estimator does both once per cloud
    for all its hypotheses).

    Returns a dict of numpy arrays:
        points (n, 3) float32: centred at the cloud centroid, in the working frame, metres.
        centroid (3,) float64: centroid of the resampled cloud, camera frame.
        R_work_cam (3, 3) float64.
        idx1, nbr1, idx2, nbr2: grouping (see `Grouping`).
    """
    row = prepare_points(points_cam, T_world_cam, frame, cfg, rng, checked, R_work_cam)
    row.update(vars(compute_grouping(row["points"], cfg)))
    return row


def group_rows(rows: Iterable[dict[str, np.ndarray]], cfg: EncoderConfig, threads: int = 1) -> list[dict[str, np.ndarray]]:
    """Add idx1, nbr1, idx2, nbr2 (see `Grouping`) to each row of `prepare_points`; returns the rows.

    `rows` may be a generator that prepares them: with `threads` > 1 each row is grouped on a
    pool of that many threads while the next one is prepared (the grouping kernels release the
    GIL, and a row's grouping depends on its points alone, so the result is the same as on one
    thread, and the rows are drawn from the generator in order, as the caller's RNG needs).
    """
    if threads <= 1:
        out = list(rows)
        for r in out:
            r.update(vars(compute_grouping(r["points"], cfg)))
        return out
    pool = thread_pool(threads)
    out, pending = [], []
    for r in rows:
        out.append(r)
        pending.append(pool.submit(compute_grouping, r["points"], cfg))
    for r, g in zip(out, pending):
        r.update(vars(g.result()))
    return out




def prepare_targets(sample: Mapping[str, Any], cloud: Mapping[str, np.ndarray], frame: str) -> dict[str, np.ndarray]:
    """Ground truth in the working frame, relative to the cloud centroid.

    The root part's rotation of a symmetric sample (continuous or n-fold) is replaced by its
    canonical member (see `canonical_symmetric_rotation`), so the target is a function of the cloud.

    Returns:
        R (P, 3, 3), t (P, 3) float64 part poses (working frame, t relative to the centroid);
        extents (P, 3) float32; symmetry () int64 (see `symmetry_order`); for articulated
        categories also the joint head's targets in the root part's frame (`joints.joint_targets`).
    """
    R_wc = cloud["R_work_cam"]
    T = np.asarray(sample["T_cam_part"], dtype=np.float64)
    R = R_wc @ T[:, :3, :3]
    t = (T[:, :3, 3] - cloud["centroid"]) @ R_wc.T
    order = symmetry_order(str(sample["category"]), bool(sample.get("handle_visible", True)))
    if order != 1:
        ref = torch.from_numpy(symmetry_reference(frame))
        up = torch.from_numpy(flip_reference(frame))
        R[0] = canonical_symmetric_rotation(torch.from_numpy(R[0]), ref, order, up).numpy()
    out = {"R": R, "t": t, "extents": np.asarray(sample["part_extents"], dtype=np.float32),
           "symmetry": np.array(order, dtype=np.int64)}
    if get_category(str(sample["category"])).num_joints:
        out.update(joint_targets(KinematicTree.from_category(str(sample["category"])), sample))
    return out


def prepare_dataset(samples: Sequence[Mapping[str, Any]], frame: str, cfg: EncoderConfig, seed: int = 0,
                    with_targets: bool = True, progress: bool = False) -> dict[str, np.ndarray]:
    """Prepare every sample once and stack: the training cache (a few MB per 1000 clouds)."""
    rng = np.random.default_rng(seed)
    rows: list[dict[str, np.ndarray]] = []
    it: Any = range(len(samples))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="grouping", leave=False)
    for i in it:
        s = samples[i]
        c = prepare_cloud(s["points"], s.get("T_world_cam"), frame, cfg, rng)
        if with_targets:
            c.update(prepare_targets(s, c, frame))
        rows.append(c)
    return {k: np.stack([r[k] for r in rows]) for k in rows[0]}


def to_torch(batch: Mapping[str, np.ndarray], device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """Numpy batch -> tensors on `device` (float64 poses become float32 except rotations kept exact)."""
    out: dict[str, torch.Tensor] = {}
    for k, v in batch.items():
        t = torch.from_numpy(np.ascontiguousarray(v))
        if t.dtype == torch.float64 and k not in ("R", "t", "centroid", "R_work_cam"):
            t = t.float()
        out[k] = t.to(device)
    return out


def index_batch(data: Mapping[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    """Rows `idx` of every array of a prepared dataset."""
    return {k: v[idx] for k, v in data.items()}
