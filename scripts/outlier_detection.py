"""What isolated-point rejection removes: strays caught and object points lost, per factor.

    python scripts/outlier_detection.py --categories can,mug,box,bottle,laptop,scissors --factors 3,4

For every 8th sample of `data/<category>-test` (50 of 400): the cloud resampled to 1024 points
(seeded), 2 % of them replaced by strays as `flow6d evaluate --perturb stray-points` does
(`perception.perturb.stray_points`, the same seeds), then `perception.processor.isolation` and the
rule of `drop_isolated` (distance above FACTOR times the median). Prints, per category and factor,
the strays flagged and the object points flagged, each as counts and percent.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from perception.perturb import stray_points
from perception.processor import isolation, resample
from sim.dataset import load
from sim.seeding import make_rng


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", default="can,mug,box,bottle,laptop,scissors")
    ap.add_argument("--factors", default="3,4")
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--every", type=int, default=8)
    args = ap.parse_args()
    factors = [float(f) for f in args.factors.split(",")]
    print(f"{'category':<10}{'factor':>7}{'strays flagged':>22}{'object points flagged':>26}")
    for category in args.categories.split(","):
        data = load(args.data / f"{category}-test")
        counts = {f: np.zeros(4, dtype=np.int64) for f in factors}  # strays hit, strays, clean hit, clean
        for i in range(0, len(data), args.every):
            p = resample(np.asarray(data[i]["points"], dtype=np.float64), 1024, np.random.default_rng(i))
            q = stray_points(p, make_rng("perturb", "stray-points", 0, i))
            stray = np.any(q != p, axis=1)
            dist = isolation(q)
            for f in factors:
                flagged = dist > f * np.median(dist)
                counts[f] += [(flagged & stray).sum(), stray.sum(), (flagged & ~stray).sum(), (~stray).sum()]
        for f in factors:
            a, b, c, d = counts[f]
            print(f"{category:<10}{f:>7g}{f'{a} / {b} ({100 * a / b:.1f} %)':>22}{f'{c} / {d} ({100 * c / d:.2f} %)':>26}")


if __name__ == "__main__":
    main()
