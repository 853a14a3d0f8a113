"""Process lifetimes: workers that do not outlive their parent, and the temp files of dead ones removed."""
from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

_PR_SET_PDEATHSIG = 1


def exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Make this process exit as soon as the process `parent_pid` dies.

    Two mechanisms, because neither alone is enough: on Linux `prctl(PR_SET_PDEATHSIG)` sends
    SIGKILL the moment the parent goes (but it tracks the parent *thread*, and it misses a parent
    that died before this call); a daemon thread also compares `os.getppid()` with `parent_pid`
    every `poll_s` seconds (an orphan is re-parented, so the id changes) and covers the rest.
    A worker killed this way may leave a temp file; the next run removes those.

    Args:
        parent_pid: the parent's pid as the parent saw it (`os.getpid()` there), passed in
            rather than read here, so that a parent already gone counts as dead.
        poll_s: watchdog period, seconds.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl here: the watchdog still works
            pass

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)  # no cleanup on purpose: the parent that would use our results is gone
            time.sleep(poll_s)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


# `.<name>.tmp-<pid>` (files) and `.<name>.tmp-<pid>-<random>` (folders); older folders have no pid.
_TEMP_PID = re.compile(r"\.tmp-(\d+)(?:-|$)")
# A temp entry without a pid is only removed once this old (seconds): its writer may be alive.
UNOWNED_TEMP_AGE_S = 3600.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temps(folder: str | os.PathLike, pattern: str = ".*.tmp-*") -> list[Path]:
    """Delete the temp files and folders in `folder` matching `pattern` whose writer is dead.

    Atomic writers name their temp entries after their pid; an entry whose pid is alive belongs
    to a run in progress (another generate sharing an object cache) and is kept. Returns what
    was removed.
    """
    removed = []
    folder = Path(folder)
    if not folder.is_dir():
        return removed
    for entry in folder.glob(pattern):
        m = _TEMP_PID.search(entry.name)
        if m is not None:
            pid = int(m.group(1))
            if pid == os.getpid() or _alive(pid):
                continue
        else:
            try:
                if time.time() - entry.lstat().st_mtime < UNOWNED_TEMP_AGE_S:
                    continue
            except FileNotFoundError:
                continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    return removed


_malloc_trim = None


def release_freed_heap() -> None:
    """Hand the heap's freed pages back to the system (glibc `malloc_trim(0)`; a no-op elsewhere).

    A long-lived process that builds and drops a simulator per episode otherwise keeps its peak
    heap: RSS grows in steps although nothing is live (scripts/memory_soak.py, docs/faults.md).
    """
    global _malloc_trim
    if _malloc_trim is None:
        try:
            import ctypes

            _malloc_trim = ctypes.CDLL("libc.so.6").malloc_trim
        except (OSError, AttributeError):
            _malloc_trim = False
    if _malloc_trim:
        _malloc_trim(0)


# glibc mallopt parameters (malloc.h) and the values `keep_freed_heap` sets.
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, M_MMAP_MAX = -1, -2, -3, -4
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's ceiling for this parameter on 64-bit
MMAP_MAX = 0  # no allocation is an mmap of its own, however large
TRIM_THRESHOLD = 256 * 1024 * 1024
TOP_PAD = 64 * 1024 * 1024


def keep_freed_heap() -> bool:
    """Let glibc reuse freed heap instead of returning it to the system after every free
    (a no-op elsewhere; returns whether it took effect).

    A training step allocates the same 10 to 70 MB activations every step; by default each block
    of 32 MiB or more is a fresh `mmap` whose pages the kernel faults in (zeroed) on first touch,
    and `free` unmaps it again: a 262144 x 32 by 32 x 64 product then took 36 ms instead of 13
    (scripts/train_ops_bench.py). With no allocation
    mmapped and up to 256 MiB of freed top kept, every step reuses warm memory
    (docs/speed.md, "Training"). For processes whose heap is their working set (training); a
    process that builds and drops simulators calls `release_freed_heap` instead.
    """
    try:
        import ctypes

        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return all(mallopt(param, value) == 1 for param, value in
               ((M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_MMAP_MAX, MMAP_MAX), (M_TRIM_THRESHOLD, TRIM_THRESHOLD),
                (M_TOP_PAD, TOP_PAD)))


__all__ = ["exit_with_parent", "remove_stale_temps", "release_freed_heap", "keep_freed_heap"]
