"""Where a training step's time goes, operation by operation (docs/speed.md, "Training").

    python -m tools.train_step_profile [--model flow6d|regression] [--threads 1] [--steps 4]

One batch-128 step of synthetic mug clouds (as `tools.estimator_bench --steps` times it), after
`sim.lifetime.keep_freed_heap` (as `flow6d train` runs), repeated `--steps` times under a torch
dispatch mode that times every aten operation. Prints the step's wall time with the timing on,
the operations' share of it, and the operations and shapes that take the most. Not
`torch.profiler`: on this machine it slowed the step's largest operations far more than its
small ones, which skewed the shares.
"""
from __future__ import annotations

import argparse
import collections
import time

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from perception.config import EncoderConfig
from perception.processor import prepare_dataset, to_torch
from perception.synthetic import make_samples
from sim.lifetime import keep_freed_heap
from tools.estimator_bench import training_step


class OpTimer(TorchDispatchMode):
    """Wall seconds per (operation, input shapes), summed over the calls."""

    def __init__(self) -> None:
        super().__init__()
        self.seconds: dict[tuple[str, tuple], float] = collections.defaultdict(float)
        self.calls: collections.Counter = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        t = time.perf_counter()
        out = func(*args, **(kwargs or {}))
        key = (str(func), tuple(tuple(a.shape) for a in args if isinstance(a, torch.Tensor))[:3])
        self.seconds[key] += time.perf_counter() - t
        self.calls[key] += 1
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=("flow6d", "regression"), default="flow6d")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()
    keep_freed_heap()
    torch.set_num_threads(args.threads)
    enc = EncoderConfig()
    data = prepare_dataset(make_samples(128, seed=0, category="mug", num_points=enc.num_points), "gravity", enc)
    batch = to_torch(data)
    step, _ = training_step(args.model, enc, data, batch)
    for _ in range(2):
        step()
    timer = OpTimer()
    t = time.perf_counter()
    with timer:
        for _ in range(args.steps):
            step()
    n = args.steps
    wall = (time.perf_counter() - t) / n
    total = sum(timer.seconds.values()) / n
    print(f"{args.model}, batch 128, {args.threads} thread(s): {wall * 1e3:.0f} ms a step with the timing on, "
          f"{total * 1e3:.0f} ms of it in aten operations")
    by_op: dict[str, float] = collections.defaultdict(float)
    for (name, _), s in timer.seconds.items():
        by_op[name] += s / n
    print("by operation:")
    for name, s in sorted(by_op.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"  {name:44s} {s * 1e3:7.1f} ms  {100 * s / total:5.1f} %")
    print("by operation and input shapes:")
    for key, s in sorted(timer.seconds.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"  {key[0]:36s} {s / n * 1e3:7.1f} ms  x{timer.calls[key] // n}  {key[1]}")


if __name__ == "__main__":
    main()
