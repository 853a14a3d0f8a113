"""Point-set neighbourhoods as compiled loops: farthest point sampling, kNN, k-th nearest distances.

The data pipeline (`processor.py`) groups every cloud before the encoder sees it: two levels of
FPS and kNN, and for noisy masks a distance from each point to its nearest neighbours. Written
as array operations these were a handful of library calls per cloud (`fpsample`, a distance
matrix, `topk`), each fast alone but together most of a batch-1 estimate. Here each is one loop
nest compiled by numba: no intermediate distance matrix, no per-call dispatch.

Conventions, which the tests hold to:
- Distances are float32 squared Euclidean, `dx*dx + dy*dy + dz*dz` in that order; comparisons use
  them directly (a square root does not change an order).
- `farthest_point_sample` starts at point 0 and breaks ties towards the *last* index: the same
  indices as `fpsample.fps_sampling(points, n, start_idx=0)`, which it replaces.
- `knn` returns the k nearest, nearest first; among equal distances the lower index comes
  first. Any k nearest set is exact; only which of several equidistant points fills the last
  place is a convention.

The kernels release the GIL (`nogil`), so batches can run on Python threads, and use no numba
thread pool of their own, so worker processes can fork after a call. The first call after an
install compiles them; the machine code is cached beside this file (`__pycache__`, or numba's
user-wide cache where that is not writable) for every later process. Inputs: C-contiguous
float32 arrays; the wrappers below convert.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _fps(points: np.ndarray, n: int) -> np.ndarray:  # pragma: no cover - compiled
    N = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    nearest = np.full(N, np.inf, np.float32)  # squared distance to the nearest chosen point
    out = np.empty(n, np.int64)
    cur = 0
    for s in range(n):
        out[s] = cur
        cx, cy, cz = x[cur], y[cur], z[cur]
        for j in range(N):
            dx = x[j] - cx
            dy = y[j] - cy
            dz = z[j] - cz
            nearest[j] = min(nearest[j], dx * dx + dy * dy + dz * dz)
        best = np.float32(-1.0)
        for j in range(N):
            if nearest[j] >= best:
                best = nearest[j]
                cur = j
    return out


@njit(cache=True, nogil=True)
def _smallest(query: np.ndarray, ref: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    S, M = query.shape[0], ref.shape[0]
    x = np.ascontiguousarray(ref[:, 0])
    y = np.ascontiguousarray(ref[:, 1])
    z = np.ascontiguousarray(ref[:, 2])
    idx = np.empty((S, k), np.int64)
    dist = np.empty((S, k), np.float32)
    row = np.empty(M, np.float32)
    for i in range(S):
        cx, cy, cz = query[i, 0], query[i, 1], query[i, 2]
        for j in range(M):
            dx = x[j] - cx
            dy = y[j] - cy
            dz = z[j] - cz
            row[j] = dx * dx + dy * dy + dz * dz
        d, ix = dist[i], idx[i]
        for m in range(k):
            d[m] = np.inf
            ix[m] = -1
        worst = d[k - 1]
        for j in range(M):
            dd = row[j]
            if dd < worst:  # strict: an equal later point does not displace an earlier one
                pos = k - 1
                while pos > 0 and d[pos - 1] > dd:
                    d[pos] = d[pos - 1]
                    ix[pos] = ix[pos - 1]
                    pos -= 1
                d[pos] = dd
                ix[pos] = j
                worst = d[k - 1]
    return idx, dist


def _f32(a: np.ndarray, name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3). Got {a.shape}.")
    return a


def farthest_point_sample(points: np.ndarray, n: int) -> np.ndarray:
    """(N, 3) -> (n,) int64 indices of exact farthest point sampling from point 0 (n <= N)."""
    p = _f32(points, "points")
    if not 1 <= n <= p.shape[0]:
        raise ValueError(f"cannot sample {n} of {p.shape[0]} points.")
    return _fps(p, int(n))


def knn(query: np.ndarray, ref: np.ndarray, k: int) -> np.ndarray:
    """(S, 3), (M, 3) -> (S, k) int64 indices of the k nearest `ref` points to each query, nearest first."""
    q, r = _f32(query, "query"), _f32(ref, "ref")
    if not 1 <= k <= r.shape[0]:
        raise ValueError(f"cannot take {k} nearest of {r.shape[0]} points.")
    return _smallest(q, r, int(k))[0]


def kth_nearest_distance(query: np.ndarray, ref: np.ndarray, k: int) -> np.ndarray:
    """(S, 3), (M, 3) -> (S,) float32 distance from each query to its k-th nearest `ref` point
    (k = 1 the nearest; a query that is itself in `ref` counts its own zero distance)."""
    q, r = _f32(query, "query"), _f32(ref, "ref")
    if not 1 <= k <= r.shape[0]:
        raise ValueError(f"cannot take {k} nearest of {r.shape[0]} points.")
    return np.sqrt(_smallest(q, r, int(k))[1][:, k - 1])
