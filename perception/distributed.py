"""Data-parallel training over processes (`torchrun --nproc-per-node N`): what `perception.train`
needs from `torch.distributed`, and nothing when it runs alone.

Every process (rank) builds the same model from the same seed, takes its share of each batch
(rows rank, rank + N, ... of the batch's sorted indices), and after the backward pass the
gradients are averaged over the ranks, so every rank applies the same update and the model
stays one model. Rank 0 decides when to stop and when to checkpoint (its clock) and tells the
others; it alone writes the checkpoint, the training state and the loss log. Each rank draws
its own noise (CFM noise, point jitter): its torch RNG is seeded from (seed, rank), and the
state file keeps every rank's RNG so a resumed run continues each one. Backend: gloo on CPU,
NCCL on CUDA.

A run that joined the process group itself leaves it when training ends (`close`): a process
that exits with the group still alive can abort (SIGABRT) while the interpreter shuts down,
when gloo's threads release tensors that still refer to Python objects.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterable

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Ranks:
    """This process's place in a data-parallel run: `rank` of `world` (1: alone)."""

    rank: int = 0
    world: int = 1
    joined: bool = False  # this process set up the group (and so takes it down in `close`)

    @property
    def leader(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, device: torch.device) -> Ranks:
        """The run `torchrun` set up (WORLD_SIZE, RANK, MASTER_ADDR, ...), joined; alone otherwise."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        joined = not dist.is_initialized()
        if joined:
            dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        return cls(dist.get_rank(), dist.get_world_size(), joined)

    def share(self, rows: Any) -> Any:
        """This rank's rows of a batch's (B,) indices."""
        return rows[self.rank::self.world]

    def agree(self, value: bool) -> bool:
        """Rank 0's `value`, on every rank."""
        if self.world == 1:
            return value
        flag = torch.tensor([1 if value else 0], dtype=torch.int64)
        dist.broadcast(flag, src=0)
        return bool(flag.item())

    def from_leader(self, value: float) -> float:
        """Rank 0's `value` (e.g. a learning rate from its clock), on every rank."""
        if self.world == 1:
            return value
        t = torch.tensor([float(value)], dtype=torch.float64)
        dist.broadcast(t, src=0)
        return float(t.item())

    def average_gradients(self, params: Iterable[torch.nn.Parameter]) -> None:
        """Every parameter's gradient averaged over the ranks (one all-reduce of them all)."""
        if self.world == 1:
            return
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= self.world
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()

    def mean_info(self, info: dict[str, float]) -> dict[str, float]:
        """The logged losses averaged over the ranks (each saw its share of the batch)."""
        if self.world == 1 or not info:
            return info
        keys = sorted(info)
        values = torch.tensor([float(info[k]) for k in keys], dtype=torch.float64)
        dist.all_reduce(values)
        return {k: float(v) / self.world for k, v in zip(keys, values)}

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's `obj`, in rank order (on every rank)."""
        if self.world == 1:
            return [obj]
        out: list[Any] = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def check_same(self, model: torch.nn.Module) -> None:
        """Raise if the ranks' weights have drifted apart (they must apply the same updates)."""
        if self.world == 1:
            return
        with torch.no_grad():
            total = torch.stack([p.detach().double().sum() for p in model.parameters()]).sum().reshape(1)
        lo, hi = total.clone(), total.clone()
        dist.all_reduce(lo, op=dist.ReduceOp.MIN)
        dist.all_reduce(hi, op=dist.ReduceOp.MAX)
        if float(hi - lo) > 1e-6 * max(1.0, abs(float(hi))):
            raise RuntimeError(f"the {self.world} training processes hold different weights (checksums "
                               f"{float(lo):.9g} to {float(hi):.9g}); their updates diverged.")

    def close(self) -> None:
        """Wait for every rank (the leader may still be writing), then leave the group this
        process joined; a group the caller set up stays theirs."""
        if self.world > 1 and self.joined and dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()


__all__ = ["Ranks"]
