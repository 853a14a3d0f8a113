"""Freed heap goes back to the system between episodes (sim.lifetime.release_freed_heap)."""
from __future__ import annotations

import ctypes.util
import subprocess
import sys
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


# Allocates a 64 MB block and prints how much of the heap glibc had mmapped while it was live and
# how much of its own heap it still held once the block was freed (`mallinfo2`, in bytes).
_HEAP = """
import ctypes, sys
import numpy as np
from sim.lifetime import keep_freed_heap

class Info(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
took = keep_freed_heap() if sys.argv[1] == "keep" else None
block = np.ones(16 * 1024 * 1024, dtype=np.float32)
mmapped = libc.mallinfo2().hblkhd
del block
print(took, mmapped, libc.mallinfo2().arena)
"""


def test_keep_freed_heap_keeps_a_64_mb_activation_on_the_heap_and_keeps_it_once_freed():
    import ctypes

    def heap(mode: str) -> tuple[str, int, int]:
        out = subprocess.run([sys.executable, "-c", _HEAP, mode], capture_output=True, text=True, check=True,
                             cwd=Path(__file__).resolve().parents[2]).stdout.split()
        return out[0], int(out[1]), int(out[2])

    try:
        ctypes.CDLL("libc.so.6").mallinfo2
    except (OSError, AttributeError):
        pytest.skip("needs glibc 2.33 or later (mallinfo2)")
    block = 64 * 1024 * 1024
    took, mmapped, held = heap("keep")
    assert took == "True" and mmapped < block <= held, (mmapped, held)
    _, mmapped, held = heap("default")  # glibc's default: the block is an mmap of its own, unmapped on free
    assert mmapped >= block > held, (mmapped, held)
