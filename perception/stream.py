"""Streaming training batches: a dataset read shard by shard and prepared batch by batch, in
bounded memory, instead of preparing every sample before the first step (`perception.train`).

Batch j of a run depends only on (seed, j), so a resumed run, or one with more loader workers,
trains on exactly the batches of an uninterrupted one:
- epoch e = j // (n // B) reads the shards in an order drawn from (seed, e), `group` shards at a
  time, with the samples of each group shuffled (a shuffle buffer of `group` shards), and cuts
  that sequence into n // B batches of B (the last partial batch of an epoch is dropped);
- batch j's clouds are prepared (`perception.processor.prepare_dataset`) with a generator drawn
  from (seed, j); with `occluded_fraction` > 0 each of its samples is cut by an occluding edge
  with that probability (`perception.perturb`), the streaming form of occluded copies; with
  `stray_fraction` > 0 each sample (cut or not) then gets 2 % stray points with that probability,
  labelled foreign (part -1) as a bled mask's pixels are.

Only the batches in flight and `2 * group` shards per dataset folder are in memory; DataLoader
workers (`workers`) prepare the next batches while the model trains on this one.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from perception.config import EncoderConfig
from perception.perturb import occluded_sample, with_strays
from perception.processor import prepare_dataset
from sim.seeding import derive_seed, make_rng

# A plain sequence without shards (samples in memory) is read as shards of this many samples.
DEFAULT_SHARD = 64


def shard_ranges(samples: Sequence[Mapping[str, Any]]) -> list[tuple[int, int]]:
    """(start, stop) of every shard of `samples`: a dataset folder's own, those of each folder of
    a `perception.train.ConcatSamples`, or chunks of `DEFAULT_SHARD` for other sequences."""
    parts = getattr(samples, "parts", None)
    if parts is not None:
        out, offset = [], 0
        for part in parts:
            out += [(a + offset, b + offset) for a, b in shard_ranges(part)]
            offset += len(part)
        return out
    if hasattr(samples, "shard_ranges"):
        return samples.shard_ranges()  # type: ignore[union-attr]
    n = len(samples)
    return [(a, min(a + DEFAULT_SHARD, n)) for a in range(0, n, DEFAULT_SHARD)]


@dataclass(frozen=True)
class BatchPlan:
    """Which samples each batch of a streaming run holds (module docstring).

    Attributes:
        shards: (start, stop) sample ranges; only samples below `n` are used.
        n: samples in use. batch_size: B. group: shards shuffled together. seed: the run's.
    """

    shards: tuple[tuple[int, int], ...]
    n: int
    batch_size: int
    group: int
    seed: int

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.n < self.batch_size:
            raise ValueError(f"a streaming run needs at least one batch: {self.n} samples, batch {self.batch_size}.")
        if self.group < 1:
            raise ValueError(f"stream_group_shards must be >= 1. Got {self.group}.")

    @property
    def per_epoch(self) -> int:
        return self.n // self.batch_size

    @functools.lru_cache(maxsize=2)
    def epoch_order(self, epoch: int) -> np.ndarray:
        """(n,) every used sample once: shards in a drawn order, shuffled within groups."""
        rng = make_rng("stream-epoch", self.seed, int(epoch))
        used = [(a, min(b, self.n)) for a, b in self.shards if a < self.n]
        order = rng.permutation(len(used))
        out = []
        for g in range(0, len(order), self.group):
            idx = np.concatenate([np.arange(*used[k]) for k in order[g:g + self.group]])
            out.append(rng.permutation(idx))
        return np.concatenate(out)

    def batch(self, j: int) -> np.ndarray:
        """(B,) sorted sample indices of batch j."""
        epoch, pos = divmod(int(j), self.per_epoch)
        B = self.batch_size
        return np.sort(self.epoch_order(epoch)[pos * B:(pos + 1) * B])


class StreamedBatches(torch.utils.data.Dataset):
    """Item j is batch j, prepared: numpy arrays of `prepare_dataset` (for `processor.to_torch`)."""

    def __init__(self, samples: Sequence[Mapping[str, Any]], plan: BatchPlan, frame: str, encoder: EncoderConfig,
                 occluded_fraction: float = 0.0, share: tuple[int, int] = (0, 1), stray_fraction: float = 0.0):
        self.samples, self.plan, self.frame, self.encoder = samples, plan, frame, encoder
        self.occluded_fraction = float(occluded_fraction)
        self.stray_fraction = float(stray_fraction)
        self.share = share  # (rank, processes): this process prepares rows rank, rank + processes, ...

    def __len__(self) -> int:
        return 2**62  # endless: the sampler says which batches a run takes

    def __getitem__(self, j: int) -> dict[str, np.ndarray]:
        rank, world = self.share
        mine = np.arange(self.plan.batch_size) % world == rank
        rows = [self.samples[int(i)] for i in self.plan.batch(j)[mine]]
        if self.occluded_fraction > 0:
            rng = make_rng("stream-occlusion", self.plan.seed, int(j), rank)
            for k, row in enumerate(rows):
                if rng.uniform() < self.occluded_fraction:
                    rows[k] = occluded_sample(row, rng)
        if self.stray_fraction > 0:  # its own generator: the cuts stay those of a run without strays
            rng = make_rng("stream-strays", self.plan.seed, int(j), rank)
            for k, row in enumerate(rows):
                if rng.uniform() < self.stray_fraction:
                    rows[k] = with_strays(row, rng)
        return prepare_dataset(rows, self.frame, self.encoder,
                               seed=derive_seed("stream-batch", self.plan.seed, int(j), rank))


class _From(torch.utils.data.Sampler):
    """Batch indices start, start + 1, ... (endless)."""

    def __init__(self, start: int):
        self.start = int(start)

    def __iter__(self):
        j = self.start
        while True:
            yield j
            j += 1

    def __len__(self) -> int:
        return 2**62


def stream_batches(batches: StreamedBatches, start: int, workers: int):
    """An iterator over prepared batches start, start + 1, ... (`workers` loader processes; 0
    prepares them in this process)."""
    # Its own generator: a loader seeds its workers from the global torch RNG otherwise, and a
    # resumed run, which makes its loader after restoring that RNG, would draw other noise.
    loader = torch.utils.data.DataLoader(batches, batch_size=None, sampler=_From(start), num_workers=workers,
                                         prefetch_factor=2 if workers > 0 else None, collate_fn=_as_is,
                                         generator=torch.Generator().manual_seed(batches.plan.seed))
    return iter(loader)


def _as_is(batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The loader's collate: a prepared batch stays numpy (`processor.to_torch` converts it)."""
    return batch


def label_subset(samples: Sequence[Mapping[str, Any]], n: int, count: int, seed: int) -> list[Mapping[str, Any]]:
    """Up to `count` of the first `n` samples (drawn from the seed, in index order): what a
    streaming run fits its translation bins and joint priors on."""
    if count >= n:
        return [samples[i] for i in range(n)]
    pick = np.sort(make_rng("stream-labels", seed).choice(n, count, replace=False))
    return [samples[int(i)] for i in pick]


__all__ = ["BatchPlan", "StreamedBatches", "shard_ranges", "stream_batches", "label_subset", "DEFAULT_SHARD"]
