"""Values derived from a module's weights (a folded BatchNorm, a projected embedding table),
computed once and reused by every inference call until the weights change."""
from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import TypeVar

import torch
from torch import Tensor, nn

T = TypeVar("T")


def weight_cached(module: nn.Module, slot: str, weights: Sequence[Tensor], compute: Callable[[], T],
                  extra: tuple[Hashable, ...] = ()) -> T:
    """`compute()`, kept on `module` under `slot` until one of `weights` changes (an optimizer step,
    a loaded state dict or a BatchNorm's running statistics bump a tensor's version) or `extra`
    (e.g. the time grid the value was made for) differs."""
    # Inference tensors (a model built under inference_mode) keep no version counter; nothing
    # trains them, so their address alone identifies them. The mode is part of the key: a value
    # made under inference_mode is an inference tensor, which autograd may not record.
    key = tuple((w.data_ptr(), -1 if w.is_inference() else w._version) for w in weights) \
        + (torch.is_inference_mode_enabled(),) + tuple(extra)
    cached = module.__dict__.get(slot)
    if cached is None or cached[0] != key:
        with torch.no_grad():
            cached = (key, compute())
        module.__dict__[slot] = cached
    return cached[1]
