"""PyBullet without its native start-up chatter.

PyBullet's C code prints a build banner on import and "argv[0]=" on connect straight to the
process's file descriptors, which garbles one-line CLI errors and progress bars. Every module
gets pybullet from here, and clients are created with `new_client`.
"""
from __future__ import annotations

import contextlib
import os
import sys
from typing import Iterator


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence fds 1 and 2 (C-level writes) for the duration of the block."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # no real descriptors (embedded interpreters): nothing to silence
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with quiet_native_output():
    import pybullet  # noqa: E402
    from pybullet_utils import bullet_client  # noqa: E402


def new_client(gui: bool = False) -> bullet_client.BulletClient:
    """A BulletClient of its own (DIRECT unless `gui`), created quietly."""
    with quiet_native_output():
        return bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


__all__ = ["pybullet", "bullet_client", "new_client", "quiet_native_output"]
