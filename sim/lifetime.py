"""Worker processes that do not outlive their parent: a killed parent leaves no orphans working on."""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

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


__all__ = ["exit_with_parent"]
