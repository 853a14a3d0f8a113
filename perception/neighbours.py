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
- Reference sets of GRID_MIN_REFERENCES points or more are searched through a uniform grid
  (each query visits the cells around its own until nothing unvisited can be nearer), so a
  query on an object's surface looks at the points near it, not at all of them. Ranked by
  (distance, index), it returns what the brute-force loop returns, index for index.

The kernels release the GIL (`nogil`), so batches can run on Python threads (a cloud's whole
two-level grouping is one call, `two_level_grouping`, so it releases the GIL once), and use no numba
thread pool of their own, so worker processes can fork after a call. The first call after an
install compiles them; the machine code is cached beside this file (`__pycache__`, or numba's
user-wide cache where that is not writable) for every later process. Inputs: C-contiguous
float32 arrays; the wrappers below convert.
"""
from __future__ import annotations

import numpy as np
from numba import njit


# Lanes of the running maxima in `_fps` and of the k smallest distances in `_kth_smallest`:
# independent accumulators the compiler can keep in vector registers, where one running maximum is
# a chain of dependent comparisons, one element at a time.
LANES = 16


@njit(cache=True, nogil=True)
def _fps(points: np.ndarray, n: int) -> np.ndarray:  # pragma: no cover - compiled
    N = points.shape[0]
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2])
    nearest = np.full(N, np.inf, np.float32)  # squared distance to the nearest chosen point
    out = np.empty(n, np.int64)
    lanes = np.empty(LANES, np.float32)
    full = N - N % LANES
    cur = 0
    for s in range(n):
        out[s] = cur
        if s == n - 1:
            break  # the last pick needs no distances after it
        cx, cy, cz = x[cur], y[cur], z[cur]
        for j in range(N):
            dx = x[j] - cx
            dy = y[j] - cy
            dz = z[j] - cz
            nearest[j] = min(nearest[j], dx * dx + dy * dy + dz * dz)
        # The farthest point: the largest distance, then the last index that has it.
        for m in range(LANES):
            lanes[m] = -1.0
        for j in range(0, full, LANES):
            for m in range(LANES):
                lanes[m] = max(lanes[m], nearest[j + m])
        best = lanes[0]
        for m in range(1, LANES):
            best = max(best, lanes[m])
        for j in range(full, N):
            best = max(best, nearest[j])
        for j in range(N - 1, -1, -1):
            if nearest[j] == best:
                cur = j
                break
    return out


@njit(cache=True, nogil=True)
def _kth_smallest(query: np.ndarray, ref: np.ndarray, k: int) -> np.ndarray:  # pragma: no cover - compiled
    """(S,) the k-th smallest squared distance from each query to `ref`, counted with
    multiplicity (the value `_smallest` puts in its last column), every query a lane: for each
    reference point its distance passes down each query's sorted k smallest, a min and a max a level."""
    S, M = query.shape[0], ref.shape[0]
    qx = np.ascontiguousarray(query[:, 0])
    qy = np.ascontiguousarray(query[:, 1])
    qz = np.ascontiguousarray(query[:, 2])
    best = np.full((k, S), np.inf, np.float32)  # best[m, i]: query i's (m + 1)-th smallest so far
    carry = np.empty(S, np.float32)
    first = best[0]
    for j in range(M):
        rx, ry, rz = ref[j, 0], ref[j, 1], ref[j, 2]
        for i in range(S):
            dx = rx - qx[i]
            dy = ry - qy[i]
            dz = rz - qz[i]
            d = dx * dx + dy * dy + dz * dz
            a = first[i]
            first[i] = min(a, d)
            carry[i] = max(a, d)
        for m in range(1, k):
            level = best[m]
            for i in range(S):
                a = level[i]
                c = carry[i]
                level[i] = min(a, c)
                carry[i] = max(a, c)
    return best[k - 1].copy()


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


# Reference sets at least this large are searched through a grid (`_grid_smallest`); smaller
# ones, where the grid's bookkeeping costs more than it saves, by brute force (`_smallest`, and
# `_kth_smallest` where only the k-th distance is asked for). On test clouds the grid speeds up
# SA1's kNN (128 centroids among 1024 or 2048 points) and not the isolation distances (every
# point among 256 references), which stay brute force.
GRID_MIN_REFERENCES = 512
# The grid has about M / GRID_POINTS_PER_CELL cells for M reference points (fewer along a flat
# axis); the points of a surface fill few of them, so an occupied cell holds more.
GRID_POINTS_PER_CELL = 1.0


@njit(cache=True, nogil=True)
def _grid_smallest(query: np.ndarray, ref: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """`_smallest` through a uniform grid over `ref`: each query visits shells of cells around
    its own until no unvisited point can be nearer than its k-th. The same result, index for
    index: candidates are ranked by (distance, index), so visiting order does not matter."""
    S, M = query.shape[0], ref.shape[0]
    lo = np.empty(3, np.float64)
    hi = np.empty(3, np.float64)
    for a in range(3):
        lo[a] = ref[0, a]
        hi[a] = ref[0, a]
    for j in range(M):
        for a in range(3):
            lo[a] = min(lo[a], ref[j, a])
            hi[a] = max(hi[a], ref[j, a])
    side = max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    G = max(1, int(np.ceil((M / GRID_POINTS_PER_CELL) ** (1.0 / 3.0))))
    h = side / G * 1.0001 + 1e-12  # cell side (m)
    margin = 1e-3 * h  # slack on every boundary distance, far above float32 rounding of a coordinate
    n = np.empty(3, np.int64)
    for a in range(3):
        n[a] = min(G, int((hi[a] - lo[a]) / h) + 1)
    # Counting sort of the points by cell; within a cell in index order.
    cell = np.empty(M, np.int64)
    start = np.zeros(n[0] * n[1] * n[2] + 1, np.int64)
    for j in range(M):
        cx = min(n[0] - 1, int((ref[j, 0] - lo[0]) / h))
        cy = min(n[1] - 1, int((ref[j, 1] - lo[1]) / h))
        cz = min(n[2] - 1, int((ref[j, 2] - lo[2]) / h))
        cell[j] = (cx * n[1] + cy) * n[2] + cz
        start[cell[j] + 1] += 1
    for c in range(len(start) - 1):
        start[c + 1] += start[c]
    order = np.empty(M, np.int64)
    fill = start[:-1].copy()
    for j in range(M):
        order[fill[cell[j]]] = j
        fill[cell[j]] += 1
    x = np.empty(M, np.float32)
    y = np.empty(M, np.float32)
    z = np.empty(M, np.float32)
    for t in range(M):
        x[t], y[t], z[t] = ref[order[t], 0], ref[order[t], 1], ref[order[t], 2]

    idx = np.empty((S, k), np.int64)
    dist = np.empty((S, k), np.float32)
    for i in range(S):
        qx, qy, qz = query[i, 0], query[i, 1], query[i, 2]
        g0 = min(max(int(np.floor((qx - lo[0]) / h)), 0), n[0] - 1)
        g1 = min(max(int(np.floor((qy - lo[1]) / h)), 0), n[1] - 1)
        g2 = min(max(int(np.floor((qz - lo[2]) / h)), 0), n[2] - 1)
        d, ix = dist[i], idx[i]
        for m in range(k):
            d[m] = np.inf
            ix[m] = M
        r = 0
        while True:
            for cx in range(max(g0 - r, 0), min(g0 + r, n[0] - 1) + 1):
                for cy in range(max(g1 - r, 0), min(g1 + r, n[1] - 1) + 1):
                    for cz in range(max(g2 - r, 0), min(g2 + r, n[2] - 1) + 1):
                        if max(abs(cx - g0), abs(cy - g1), abs(cz - g2)) != r:
                            continue  # an inner shell's cell, visited before
                        c = (cx * n[1] + cy) * n[2] + cz
                        for t in range(start[c], start[c + 1]):
                            dx = x[t] - qx
                            dy = y[t] - qy
                            dz = z[t] - qz
                            dd = dx * dx + dy * dy + dz * dz
                            j = order[t]
                            if dd < d[k - 1] or (dd == d[k - 1] and j < ix[k - 1]):
                                pos = k - 1
                                while pos > 0 and (d[pos - 1] > dd or (d[pos - 1] == dd and ix[pos - 1] > j)):
                                    d[pos] = d[pos - 1]
                                    ix[pos] = ix[pos - 1]
                                    pos -= 1
                                d[pos] = dd
                                ix[pos] = j
            if g0 - r <= 0 and g1 - r <= 0 and g2 - r <= 0 and g0 + r >= n[0] - 1 and g1 + r >= n[1] - 1 \
                    and g2 + r >= n[2] - 1:
                break  # every cell visited
            # An unvisited point lies outside the block of visited cells, so at least this far away.
            b = min(qx - (lo[0] + (g0 - r) * h), lo[0] + (g0 + r + 1) * h - qx,
                    qy - (lo[1] + (g1 - r) * h), lo[1] + (g1 + r + 1) * h - qy,
                    qz - (lo[2] + (g2 - r) * h), lo[2] + (g2 + r + 1) * h - qz) - margin
            if b > 0 and d[k - 1] < b * b:
                break
            r += 1
    return idx, dist


@njit(cache=True, nogil=True)
def _nearest(query: np.ndarray, ref: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """(S, k) indices and squared distances of the k nearest, by grid or brute force by size."""
    if ref.shape[0] >= GRID_MIN_REFERENCES:
        return _grid_smallest(query, ref, k)
    return _smallest(query, ref, k)


@njit(cache=True, nogil=True)
def _two_levels(points: np.ndarray, s1: int, k1: int, s2: int, k2: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    idx1 = _fps(points, s1)
    c1 = np.ascontiguousarray(points[idx1])
    nbr1 = _nearest(c1, points, k1)[0]
    idx2 = _fps(c1, s2)
    nbr2 = _nearest(np.ascontiguousarray(c1[idx2]), c1, k2)[0]
    return idx1, nbr1, idx2, nbr2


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
    return _nearest(q, r, int(k))[0]


def two_level_grouping(points: np.ndarray, s1: int, k1: int, s2: int, k2: int
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A set-abstraction encoder's two levels of grouping, in one compiled call (one release of
    the GIL, where four calls took and gave it back four times on a thread that shares it):

        idx1 = farthest_point_sample(points, s1);  nbr1 = knn(points[idx1], points, k1)
        idx2 = farthest_point_sample(points[idx1], s2);  nbr2 = knn(points[idx1][idx2], points[idx1], k2)

    Args:
        points: (N, 3); s2 <= s1 <= N, k1 <= N, k2 <= s1.
    Returns:
        idx1 (s1,), nbr1 (s1, k1), idx2 (s2,), nbr2 (s2, k2), int64; the indices of those four calls.
    """
    p = _f32(points, "points")
    if not (1 <= s2 <= s1 <= p.shape[0] and 1 <= k1 <= p.shape[0] and 1 <= k2 <= s1):
        raise ValueError(f"cannot group {p.shape[0]} points into {s1} x {k1}, then {s2} x {k2}.")
    return _two_levels(p, int(s1), int(k1), int(s2), int(k2))


def kth_nearest_distance(query: np.ndarray, ref: np.ndarray, k: int) -> np.ndarray:
    """(S, 3), (M, 3) -> (S,) float32 distance from each query to its k-th nearest `ref` point
    (k = 1 the nearest; a query that is itself in `ref` counts its own zero distance)."""
    q, r = _f32(query, "query"), _f32(ref, "ref")
    if not 1 <= k <= r.shape[0]:
        raise ValueError(f"cannot take {k} nearest of {r.shape[0]} points.")
    if r.shape[0] >= GRID_MIN_REFERENCES:
        return np.sqrt(_grid_smallest(q, r, int(k))[1][:, k - 1])
    return np.sqrt(_kth_smallest(q, r, int(k)))
