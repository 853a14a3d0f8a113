"""Atomic instance folders: build into a temporary folder beside the target, then rename it in.

A killed process leaves at most a hidden `.*.tmp-*` folder, never a half-written instance, and
concurrent workers building the same instance both end up loading the one that was renamed first.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from sim.categories.instance import INSTANCE_FILE, Instance


def _try_load(directory: Path) -> Instance | None:
    if not (directory / INSTANCE_FILE).exists():
        return None
    try:
        return Instance.load(directory)
    except (ValueError, KeyError, TypeError):  # stale version or damaged: rebuild it
        return None


def cached_build(directory: Path, build: Callable[[Path], None]) -> Instance:
    """Load the instance in `directory`, or run `build(tmp)` and move `tmp` to `directory`.

    Args:
        directory: the instance's final folder.
        build: writes the URDF, meshes and instance.json into the empty folder it is given.
    """
    directory = Path(directory)
    found = _try_load(directory)
    if found is not None:
        return found
    directory.parent.mkdir(parents=True, exist_ok=True)
    # The pid in the name tells a later run whether the writer is still alive (sim.lifetime).
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.tmp-{os.getpid()}-", dir=directory.parent))
    try:
        build(tmp)
        os.chmod(tmp, 0o755)  # mkdtemp's 0700 would hide the cache from other users
        if directory.exists() and _try_load(directory) is None:
            # A stale or damaged instance from another version: move it aside, then replace it.
            trash = Path(tempfile.mkdtemp(prefix=f".{directory.name}.tmp-{os.getpid()}-old-", dir=directory.parent))
            os.replace(directory, trash / "old")
            shutil.rmtree(trash, ignore_errors=True)
        try:
            os.rename(tmp, directory)
        except OSError:
            if _try_load(directory) is None:  # not a lost race with another worker: a real failure
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return Instance.load(directory)
