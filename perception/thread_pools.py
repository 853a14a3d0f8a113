"""One thread pool per size per process, for compiled kernels that release the GIL.

The grouping loops (`processor.group_rows`) and the training pass's pooling kernels
(`max_pool.py`) split their work over torch's thread count on these pools. A pool is kept for
the process's life (a caller on another thread may still be submitting to it) and forgotten
after a fork, whose child inherits the pool objects but none of their threads.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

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
