"""Freed heap goes back to the system between episodes (sim.lifetime.release_freed_heap)."""
from __future__ import annotations

import ctypes.util
from pathlib import Path

import numpy as np
import pytest

from sim.lifetime import release_freed_heap


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


@pytest.mark.skipif(not Path("/proc/self/status").exists() or ctypes.util.find_library("c") is None,
                    reason="Linux with glibc only")
def test_freed_heap_below_a_live_block_is_returned():
    # 2000 blocks of 100 KB (under glibc's mmap threshold: they come from the heap), then one live
    # block above them, so freeing the 2000 cannot shrink the heap from its top by itself.
    blocks = [np.ones(100_000 // 8) for _ in range(2000)]
    live = np.ones(100_000 // 8)
    del blocks
    before = rss_mib()
    release_freed_heap()
    after = rss_mib()
    assert before - after > 100, (before, after)
    assert live.sum() == len(live)


def test_keep_freed_heap_sets_glibc_parameters_or_says_it_could_not():
    import ctypes

    from sim.lifetime import keep_freed_heap

    try:
        ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        assert keep_freed_heap() is False
        return
    assert keep_freed_heap() is True
