"""Scissors on the hard split: what the large per-part errors are, and which views they come from.

    python scripts/scissors_views.py [--checkpoint assets/checkpoints/scissors.pt] [--data data/scissors-hard-test]

Scores the hard test split (visib_fract >= 0.3, evaluation seed 0) and splits the lower blade's
(the root's) rotation errors:

- by the axis of the error rotation, in the object's frame (z: the pivot, normal to the blades);
- against the blade-swapping half turn: procedural scissors (`sim.categories.articulated.scissors`)
  are two blades of one outline, mirrored across the long axis, so turned half over about that
  axis the lower blade takes the upper one's place at the same pivot angle. The swapped pose is
  the upper blade's box frame turned by pi about x for the root, the lower one's for the child;
- by camera elevation (the single world's views span 20 to 65 deg, the hard world's 5 to 88) and
  by visible fraction.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.evaluate import VisibleSubset, evaluate
from sim.dataset import load
from sim.geometry import matrix_to_quat, rotation_angle_deg

HALF_TURN_X = np.diag([1.0, -1.0, -1.0])
MISSED_DEG = 15.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="assets/checkpoints/scissors.pt")
    ap.add_argument("--data", default="data/scissors-hard-test")
    ap.add_argument("--min-visib", type=float, default=0.3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = VisibleSubset(load(args.data), args.min_visib)
    samples = [data[i] for i in range(len(data))]
    res = evaluate(Flow6DEstimator.from_checkpoint(args.checkpoint), samples, kind="flow6d", latency_samples=1, seed=0)
    R_gt = np.stack([np.asarray(s["T_cam_part"], dtype=np.float64)[:, :3, :3] for s in samples])  # (M, 2, 3, 3)
    R_pred = np.asarray(res.R_pred, dtype=np.float64)
    direct = np.stack([rotation_angle_deg(R_pred[:, p], R_gt[:, p]) for p in range(2)], axis=1)  # (M, 2)
    swapped = np.stack([rotation_angle_deg(R_pred[:, 0], R_gt[:, 1] @ HALF_TURN_X),
                        rotation_angle_deg(R_pred[:, 1], R_gt[:, 0] @ HALF_TURN_X)], axis=1)
    root = direct[:, 0]
    missed = root > MISSED_DEG
    q = matrix_to_quat(np.einsum("mji,mjk->mik", R_gt[:, 0], R_pred[:, 0]))  # the error, in the object's frame
    axis = q[:, :3] / np.maximum(np.linalg.norm(q[:, :3], axis=1, keepdims=True), 1e-12)
    about_z = np.abs(axis[:, 2]) > np.cos(np.radians(10.0))
    print(f"{args.data}: {len(samples)} samples with visib_fract >= {args.min_visib}")
    print(f"per-part rotation mean (lower, upper blade): {direct[:, 0].mean():.1f}, {direct[:, 1].mean():.1f} deg; "
          f"root median {np.median(root):.1f}, 90th percentile {np.percentile(root, 90):.1f} deg")
    print(f"root off by more than {MISSED_DEG:.0f} deg: {missed.sum()} ({100 * missed.mean():.1f} %); of them, "
          f"turned about the pivot axis (within 10 deg of z): {about_z[missed].sum()}")
    swap = (direct.mean(1) > 90.0) & (swapped.mean(1) < MISSED_DEG)
    print(f"explained by the blade-swapping half turn (> 90 deg as scored, < {MISSED_DEG:.0f} swapped): {swap.sum()}")
    T_world_cam = np.stack([np.asarray(s["T_world_cam"], dtype=np.float64) for s in samples])
    elevation = np.degrees(np.arcsin(np.clip(-T_world_cam[:, 2, 2], -1.0, 1.0)))  # optical axis below horizontal
    visib = np.array([float(s["visib_fract"]) for s in samples])
    for lo, hi in ((0, 10), (10, 20), (20, 30), (30, 45), (45, 65), (65, 90)):
        m = (elevation >= lo) & (elevation < hi)
        full = m & (visib >= 0.9)
        if m.any():
            print(f"elevation {lo:2d}-{hi:2d} deg: n={m.sum():3d}  missed {100 * missed[m].mean():5.1f} %  root mean "
                  f"{root[m].mean():5.1f} deg  (visib_fract >= 0.9: n={full.sum():3d}, missed "
                  f"{100 * missed[full].mean() if full.any() else float('nan'):5.1f} %)")
    for lo, hi in ((0.9, 1.01), (0.6, 0.9), (0.3, 0.6)):
        m = (visib >= lo) & (visib < hi)
        if m.any():
            print(f"visib_fract {lo:.1f}-{min(hi, 1.0):.1f}: n={m.sum():3d}  missed {100 * missed[m].mean():5.1f} %")


if __name__ == "__main__":
    main()
