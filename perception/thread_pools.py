"""One thread pool per size per process, for compiled kernels that release the GIL.

The grouping loops (`processor.group_rows`) and the training pass's fused kernels
(`max_pool.py`) split their work over torch's thread count on these pools
(`split`, `run_split`, `per_thread`). A pool is kept for
the process's life (a caller on another thread may still be submitting to it) and forgotten
after a fork, whose child inherits the pool objects but none of their threads.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def thread_pool(threads: int) -> ThreadPoolExecutor:
    """The process's pool of `threads` threads, made on first use."""
    with _POOLS_LOCK:
        if threads not in _POOLS:
            _POOLS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="kernels")
        return _POOLS[threads]


def _forget_pools() -> None:
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()  # the parent's may have been held at the fork


os.register_at_fork(after_in_child=_forget_pools)


def split(n: int) -> list[tuple[int, int]]:
    """[lo, hi) spans of n rows, one per thread of torch's thread count (fewer for small n)."""
    parts = max(1, min(torch.get_num_threads(), n))
    edges = np.linspace(0, n, parts + 1).astype(np.int64)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def run_split(kernel, *args) -> None:
    """kernel(*args, lo, hi) over the first dimension of args[0], on torch's thread count."""
    spans = split(args[0].shape[0])
    if len(spans) == 1:
        kernel(*args, *spans[0])
        return
    futures = [thread_pool(len(spans)).submit(kernel, *args, lo, hi) for lo, hi in spans]
    for f in futures:
        f.result()


def per_thread(kernel, args: tuple, *shapes: tuple[int, ...], dtype: np.dtype, n: int) -> list[np.ndarray]:
    """kernel(*args, *accumulators, lo, hi) over n rows on torch's thread count, with zeroed float
    accumulators of `shapes` per thread; returns each accumulator summed over the threads."""
    spans = split(n)
    acc = [np.zeros((len(spans),) + s, dtype) for s in shapes]
    futures = [thread_pool(len(spans)).submit(kernel, *args, *(a[i] for a in acc), lo, hi)
               for i, (lo, hi) in enumerate(spans)]
    for f in futures:
        f.result()
    return [a.sum(0) for a in acc]
