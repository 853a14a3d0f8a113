"""Argument checks shared by the logging helpers: shapes, colours and labels, with clear errors."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

ColorLike = Sequence[int] | np.ndarray


def as_array(a: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    # float64 in, checked shape: a transposed input would otherwise draw nonsense without error.
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != len(shape) or any(s not in (-1, n) for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}. Got {a.shape}.")
    return a


def as_colors(color: ColorLike | None) -> np.ndarray | None:
    if color is None:
        return None
    return np.asarray(color, dtype=np.uint8)


def as_labels(labels: Sequence[str] | None, count: int) -> list[str] | None:
    if labels is None:
        return None
    labels = [str(s) for s in labels]
    if len(labels) != count:
        raise ValueError(f"need {count} labels. Got {len(labels)}.")
    return labels
