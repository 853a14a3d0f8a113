"""Stand-ins for the expensive parts, with faults switched on from the file system.

The benchmark's workers are separate processes, so the switches are files in the folder named by
`FLOW6D_FAULT_DIR` (inherited by spawned workers through the environment):
    block-<seed>        the episode of that seed waits while the file exists
    kill-always-<seed>  the process running that episode kills itself with SIGKILL, every time
    pid-<seed>          written by the episode of that seed: the pid of the process running it
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from grasping.types import EpisodeResult, Reason

FAULT_DIR = "FLOW6D_FAULT_DIR"
SLEEP = "FLOW6D_FAULT_SLEEP"


def fake_episode(category: str, seed: int, estimator, disturb: bool = False, config=None,
                 checkpoint_dir=None) -> EpisodeResult:
    """An episode in milliseconds: the outcome is a fixed function of (category, seed)."""
    folder = Path(os.environ.get(FAULT_DIR, "/nonexistent"))
    if folder.is_dir():
        # Written whole, then renamed: a reader that sees the file sees the pid (a plain write
        # let `kill_blocked_trial` read an empty file on a slow machine).
        part = folder / f"pid-{seed}.{os.getpid()}.part"
        part.write_text(str(os.getpid()))
        os.replace(part, folder / f"pid-{seed}")
        if (folder / f"kill-always-{seed}").exists():
            os.kill(os.getpid(), signal.SIGKILL)
        while (folder / f"block-{seed}").exists():
            time.sleep(0.02)
    time.sleep(float(os.environ.get(SLEEP, "0")))
    ok = (seed + len(category)) % 3 != 0
    return EpisodeResult(ok, Reason.SUCCESS if ok else Reason.SLIP, seed, timings={"sim": 0.001},
                         detail="" if ok else "fake slip")


def no_setup() -> None:
    """A worker initializer with nothing to set up."""


def double(job: int) -> int:
    """A job whose bad input is an error of the job itself."""
    if job < 0:
        raise ValueError(f"negative job {job}")
    return 2 * job


def wait_for(path: Path, timeout: float = 60.0) -> None:
    """Wait until `path` exists (a stand-in's signal), failing the test after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} never appeared")
        time.sleep(0.02)


def kill_blocked_trial(folder: Path, seed: int, timeout: float = 60.0) -> int:
    """Kill (SIGKILL) the process running the trial of `seed`, held by its `block-<seed>` file,
    then lift the block so its retry runs normally; returns the killed pid."""
    wait_for(folder / f"pid-{seed}", timeout)
    pid = int((folder / f"pid-{seed}").read_text())
    (folder / f"pid-{seed}").unlink()
    os.kill(pid, signal.SIGKILL)
    (folder / f"block-{seed}").unlink()
    return pid
