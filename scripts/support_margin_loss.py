"""How much of each cloud the table-point removal (`encoder.support_margin`) leaves, per category.

    python scripts/support_margin_loss.py [--data data/scissors-hard-test] [--margins 0.003 0.006 0.01]

For every sample of a dataset, the fraction of its stored points that
`perception.processor.above_support` (the estimator's own removal) keeps: those more than MARGIN
above the table plane, or all of them where fewer than its minimum would remain; then the 5th,
50th and 95th percentiles of that fraction over the dataset. A flat object (scissors blades 2
to 6 mm thick) loses most of its cloud to a margin a bowl or a box does not notice.
"""
from __future__ import annotations

import argparse

import numpy as np

from perception.processor import above_support
from sim.dataset import load


def kept_fractions(directory: str, margin: float) -> np.ndarray:
    """(N,) fraction of each sample's points kept by a `margin` (m) table-point removal."""
    data = load(directory)
    out = []
    for i in range(len(data)):
        sample = data[i]
        points = np.asarray(sample["points"], dtype=np.float64)
        kept = above_support(points, np.asarray(sample["T_world_cam"], dtype=np.float64), margin)
        out.append(len(kept) / max(1, len(points)))
    return np.asarray(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="data/scissors-hard-test")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.003, 0.006, 0.01])
    args = parser.parse_args()
    print(f"{args.data}: fraction of each cloud's points kept, percentiles 5 / 50 / 95")
    for margin in args.margins:
        p5, p50, p95 = np.percentile(kept_fractions(args.data, margin), [5, 50, 95])
        print(f"  support_margin {margin * 1000:4.1f} mm: {p5:.3f} / {p50:.3f} / {p95:.3f}")


if __name__ == "__main__":
    main()
