"""Milliseconds per call of the grouping functions (`perception.neighbours` through
`perception.processor`), the median of many calls, on synthetic mug clouds:

    python scripts/neighbours_bench.py [--points 1024 2048] [--clouds 20] [--repeats 30]

- fps: `farthest_point_sample(cloud, 128)` (the encoder's SA1 centroids);
- isolation: `processor.isolation(cloud)` (every point's 2nd nearest among the first 256);
- grouping: `processor.compute_grouping(cloud, encoder config)` (both set abstractions).

It imports whatever `perception` is on PYTHONPATH, so an older checkout runs it the same way
(`PYTHONPATH=OLD python scripts/neighbours_bench.py`). One thread: the functions use one core.
"""
from __future__ import annotations

import argparse
import time
from typing import Callable

import numpy as np

from perception.config import EncoderConfig
from perception.neighbours import farthest_point_sample
from perception.processor import compute_grouping, isolation
from perception.synthetic import make_samples


def median_ms(fn: Callable[[np.ndarray], object], clouds: list[np.ndarray], repeats: int) -> float:
    """Median wall ms of `fn(cloud)` over `repeats` passes through `clouds`, after one warm-up pass."""
    for c in clouds:
        fn(c)
    times = []
    for _ in range(repeats):
        for c in clouds:
            t = time.perf_counter()
            fn(c)
            times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, nargs="+", default=[1024, 2048])
    ap.add_argument("--clouds", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    enc = EncoderConfig()
    print(f"{'points':>6} {'fps ms':>8} {'isolation ms':>13} {'grouping ms':>12}")
    for n in args.points:
        clouds = [s["points"] for s in make_samples(args.clouds, seed=args.seed, num_points=n)]
        fps = median_ms(lambda c: farthest_point_sample(c, enc.sa1_centroids), clouds, args.repeats)
        iso = median_ms(isolation, clouds, args.repeats)
        grp = median_ms(lambda c: compute_grouping(c, enc), clouds, args.repeats)
        print(f"{n:>6} {fps:>8.3f} {iso:>13.3f} {grp:>12.3f}")


if __name__ == "__main__":
    main()
