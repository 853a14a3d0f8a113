"""The training step's costly operations, timed one by one (docs/speed.md, "Training").

    python scripts/train_ops_bench.py [--threads 2] [--repeats 9]

Each operation at the shapes of a batch-128 step, median wall ms; the allocation lines run twice,
in a child process with glibc's default heap and in one after `sim.lifetime.keep_freed_heap`.
Run it on an otherwise idle machine.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import torch


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) * 1e3


def heap_ops(repeats: int) -> None:
    x, w = torch.randn(262144, 32), torch.randn(64, 32)
    print(f"  zero-filled 67 MB tensor                 {median_ms(lambda: torch.zeros(262144, 64), repeats):7.1f} ms")
    print(f"  262144 x 32 by 32 x 64 product           {median_ms(lambda: x @ w.t(), repeats):7.1f} ms")


def pooling_ops(repeats: int) -> None:
    from perception.max_pool import max_pool

    z = torch.randn(128, 128, 16, 64, requires_grad=True)
    g = torch.randn(128, 128, 64)
    idx = z.detach().max(dim=2).indices
    with torch.no_grad():
        print(f"  max(dim) with indices, forward           {median_ms(lambda: z.max(dim=2), repeats):7.1f} ms")
        print(f"  its backward: zero fill and scatter      "
              f"{median_ms(lambda: torch.zeros_like(z).scatter_(2, idx.unsqueeze(2), g.unsqueeze(2)), repeats):7.1f} ms")
        print(f"  amax, forward                            {median_ms(lambda: z.amax(dim=2), repeats):7.1f} ms")
    print(f"  max_pool forward + backward              {median_ms(lambda: max_pool(z, 2).backward(g), repeats):7.1f} ms")
    x, gz = torch.randn(262144, 3), torch.randn(262144, 32)
    print(f"  3-channel weight gradient, grad.T @ x    {median_ms(lambda: gz.t() @ x, repeats):7.1f} ms")
    print(f"  the same as (x.T @ grad).T               {median_ms(lambda: (x.t() @ gz).t(), repeats):7.1f} ms")
    # SA2's gather of the SA1 features at its neighbours, forward and backward.
    from perception.encoder import gather

    f1 = torch.randn(128, 128, 64, requires_grad=True)
    nbr2 = torch.randint(0, 128, (128, 32, 16), generator=torch.Generator().manual_seed(0))
    g2 = torch.randn(128, 32, 16, 64)
    b = torch.arange(128).view(128, 1, 1)
    print(f"  SA2 gather by indexing, fwd + bwd        {median_ms(lambda: f1[b, nbr2].backward(g2), repeats):7.1f} ms")
    print(f"  by index_select (encoder.gather)         {median_ms(lambda: gather(f1, nbr2).backward(g2), repeats):7.1f} ms")


def fused_ops(repeats: int) -> None:
    """The set abstractions' fused last layers (perception/max_pool.py) against the same layers as
    tensor operations with `amax`, forward and backward, at SA1's and SA2's batch-128 shapes."""
    from torch import nn

    from perception.max_pool import linear_batch_norm_max_pool, two_layer_max_pool

    torch.manual_seed(0)
    x = torch.randn(128 * 128, 16, 3)  # SA1's neighbour offsets
    first, second = nn.Linear(3, 32), nn.Linear(32, 64, bias=False)
    g1 = torch.randn(128 * 128, 64)
    unfused = lambda: (torch.relu(first(x)) @ second.weight.t()).amax(1).backward(g1)  # noqa: E731
    print(f"  SA1 two layers + max, as tensor ops      {median_ms(unfused, repeats):7.1f} ms")
    print(f"  fused (two_layer_max_pool)               "
          f"{median_ms(lambda: two_layer_max_pool(x, first, second, 1).backward(g1), repeats):7.1f} ms")
    h = torch.rand(128 * 32, 16, 64, requires_grad=True)  # SA2's last input
    linear, bn = nn.Linear(64, 128, bias=False), nn.BatchNorm1d(128)
    g2 = torch.randn(128 * 32, 128)
    unfused = lambda: bn(linear(h.view(-1, 64))).view(128 * 32, 16, 128).amax(1).backward(g2)  # noqa: E731
    print(f"  SA2 Linear + BatchNorm + max, tensor ops {median_ms(unfused, repeats):7.1f} ms")
    print(f"  fused (linear_batch_norm_max_pool)       "
          f"{median_ms(lambda: linear_batch_norm_max_pool(h, linear, bn, 1).backward(g2), repeats):7.1f} ms")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--heap", choices=("default", "kept"), help=argparse.SUPPRESS)  # the child processes
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.heap:
        if args.heap == "kept":
            from sim.lifetime import keep_freed_heap

            keep_freed_heap()
        heap_ops(args.repeats)
        return
    print(f"threads={args.threads}, median of {args.repeats}")
    for heap in ("default", "kept"):
        print(f"glibc heap: {heap}")
        sys.stdout.flush()
        subprocess.run([sys.executable, __file__, "--heap", heap, "--threads", str(args.threads),
                        "--repeats", str(args.repeats)], check=True)
    print("pooling and products (heap kept)")
    from sim.lifetime import keep_freed_heap

    keep_freed_heap()
    pooling_ops(args.repeats)
    print("the set abstractions' fused last layers (heap kept)")
    fused_ops(args.repeats)


if __name__ == "__main__":
    main()
