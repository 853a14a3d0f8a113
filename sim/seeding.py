"""The one seeding helper: seeds python, numpy and torch, and derives independent child RNGs."""
from __future__ import annotations

import contextlib
import hashlib
import random
from typing import Iterator

import numpy as np


def set_seed(seed: int) -> None:
    """Seed python's `random`, numpy's legacy global RNG and torch (if installed)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    try:
        import torch
    except ImportError:  # sim works without torch
        return
    torch.manual_seed(seed)


def derive_seed(*parts: object) -> int:
    """A stable 63-bit seed from any tuple of printable parts, e.g. ("train", 3, "shard").

    Stable across processes and python versions (unlike `hash`), so shard `k` of a run gets the same
    stream whichever worker generates it.
    """
    digest = hashlib.sha256(repr(parts).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def make_rng(*parts: object) -> np.random.Generator:
    """A numpy Generator seeded by `derive_seed(*parts)`."""
    return np.random.default_rng(derive_seed(*parts))


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run a block with all global RNGs seeded, restoring their previous state afterwards."""
    py_state = random.getstate()
    np_state = np.random.get_state()
    try:
        import torch

        torch_state = torch.random.get_rng_state()
    except ImportError:
        torch = None  # type: ignore[assignment]
    set_seed(seed)
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)
        if torch is not None:
            torch.random.set_rng_state(torch_state)
