"""Where the root's translation goes wrong under the occluding edge: along the cut, across it, or
in depth, and how far the visible points' own centre moved.

    python scripts/edge_translation.py --checkpoint assets/checkpoints/drawer.pt --data data/drawer-test

Scores the set as `flow6d evaluate --perturb occluding-edge` does (perturbation and evaluation
seed 0) and splits each root translation error (camera frame) into three parts: along the cut's
image direction (positive: toward the hidden side), across it in the image plane, and along the
camera's depth axis. Beside them, the shift of the kept points' centroid from the whole cloud's
along the same direction: what an estimate that took the visible points' centre would be off by,
before any learned correction. Prints the root's box diagonal (what the 5 cm threshold is
against), the means, the share of objects off by more than 5 cm, and for those, which part is
the largest.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.evaluate import evaluate
from perception.perturb import PerturbedSamples, occluding_edge_draw, occluding_edge_indices
from sim.dataset import load
from sim.seeding import make_rng

KIND = "occluding-edge"
OFF_CM = 5.0  # the 10deg5cm translation threshold


def cut_direction(i: int, seed: int) -> np.ndarray:
    """(3,) camera-frame unit vector of sample i's cut, pointing to the hidden side: the image
    direction `perception.perturb.occluding_edge_indices` draws, in the camera's x-y plane."""
    _, angle = occluding_edge_draw(make_rng("perturb", KIND, seed, i))
    return np.array([np.cos(angle), np.sin(angle), 0.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    est = Flow6DEstimator.from_checkpoint(args.checkpoint)
    base = load(args.data)
    data = PerturbedSamples(base, KIND, args.seed)
    samples = [data[i] for i in range(len(data))]
    res = evaluate(est, samples, kind="regression" if est.model_type == "regression" else "flow6d",
                   latency_samples=1, seed=args.seed)
    t_gt = np.stack([np.asarray(s["T_cam_part"], dtype=np.float64)[0, :3, 3] for s in samples])
    err = (np.asarray(res.t_pred, dtype=np.float64)[:, 0] - t_gt) * 100.0  # (M, 3) cm
    d = np.stack([cut_direction(i, args.seed) for i in range(len(samples))])  # (M, 3)
    across = np.stack([-d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)
    parts = np.stack([(err * d).sum(1), (err * across).sum(1), err[:, 2]], axis=1)  # (M, 3): along, across, depth
    shift = []
    for i in range(len(samples)):
        p = np.asarray(base[i]["points"], dtype=np.float64)
        kept = np.unique(occluding_edge_indices(p, make_rng("perturb", KIND, args.seed, i)))
        shift.append((p[kept].mean(0) - p.mean(0)) @ d[i] * 100.0)
    shift = np.asarray(shift)
    off = np.linalg.norm(err, axis=1) > OFF_CM
    print(f"{args.data} under the occluding edge ({len(samples)} objects, {est.category}): translation mean "
          f"{np.linalg.norm(err, axis=1).mean():.2f} cm, over {OFF_CM:g} cm {100 * off.mean():.1f} %")
    diag = np.array([np.linalg.norm(np.asarray(s["part_extents"], dtype=np.float64)[0]) for s in samples]) * 100.0
    print(f"  root box diagonal: mean {diag.mean():.1f} cm; {OFF_CM:g} cm is {100 * np.mean(OFF_CM / diag):.1f} % of it (mean)")
    names = ("along the cut", "across it", "depth")
    for k, name in enumerate(names):
        print(f"  {name:14s} mean |error| {np.abs(parts[:, k]).mean():.2f} cm, mean signed {parts[:, k].mean():+.2f} cm")
    print(f"  the kept points' centroid moved {shift.mean():+.2f} cm along the cut (mean; {np.abs(shift).mean():.2f} "
          f"cm |mean|): an estimate at the visible centre would be off by that toward the visible side")
    if off.any():
        largest = np.abs(parts[off]).argmax(1)
        share = ", ".join(f"{name} {100 * np.mean(largest == k):.0f} %" for k, name in enumerate(names))
        print(f"  of the {off.sum()} over {OFF_CM:g} cm, the largest part is: {share}; their mean signed error along "
              f"the cut {parts[off, 0].mean():+.2f} cm, their centroid shift {shift[off].mean():+.2f} cm")


if __name__ == "__main__":
    main()
