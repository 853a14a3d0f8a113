"""What an articulated checkpoint's per-part rotation means are made of: the few objects missed by
a wide margin, and whether a part's miss is its joint state or its root's pose.

    python scripts/articulated_misses.py --checkpoint assets/checkpoints/laptop.pt --data data/laptop-hard-test
    python scripts/articulated_misses.py --checkpoint assets/checkpoints/eyeglasses.pt --data data/eyeglasses-hard-test

Scores the split (visib_fract >= 0.3, evaluation seed 0, the checkpoint's pooling, as
`flow6d evaluate --min-visib 0.3` does) and prints, per part:

- the rotation error's mean, median, and the share of objects off by more than 15 deg (a miss);
- the part of the mean the misses make (the mean over the rest is what the other objects add);
- for a child part, how many misses have the root missed too, and how many have the joint's state
  off by more than 15 deg (revolute) or 5 cm (prismatic);
- how many misses are of objects shown near closed (every joint within the lowest 10 % of its
  range, as `--closed-fraction` draws them), and how many such objects the split holds;
- for a child part, the same over the objects where it holds at least 2 % of the cloud's points
  and over those where it holds fewer (a part hidden behind the others or a neighbour);
- for the root, the angle of the error rotation and whether its axis is the object's z (a turn
  in the table plane for a standing object).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.evaluate import GROSS_MISS_DEG, VisibleSubset, evaluate
from sim.categories import get_category
from sim.dataset import load
from sim.geometry import matrix_to_quat, rotation_angle_deg
from sim.sampling import GenerationConfig

MISSED_DEG = GROSS_MISS_DEG
STATE_MISS = {"revolute": np.radians(15.0), "prismatic": 0.05}
CLOSED_SPAN = GenerationConfig.closed_span  # how `--closed-fraction` draws a closed object
SEEN_SHARE = 0.02  # a child part with fewer of the cloud's points (about 20 of 1024) is hardly seen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--min-visib", type=float, default=0.3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    est = Flow6DEstimator.from_checkpoint(args.checkpoint)
    spec = get_category(est.category)
    if not spec.joints:
        raise SystemExit(f"{args.checkpoint}: {est.category} has no joints; this script is for articulated categories.")
    data = VisibleSubset(load(args.data), args.min_visib)
    samples = [data[i] for i in range(len(data))]
    res = evaluate(est, samples, kind="flow6d", latency_samples=1, seed=0)
    R_gt = np.stack([np.asarray(s["T_cam_part"], dtype=np.float64)[:, :3, :3] for s in samples])  # (M, P, 3, 3)
    R_pred = np.asarray(res.R_pred, dtype=np.float64)
    err = np.stack([rotation_angle_deg(R_pred[:, p], R_gt[:, p]) for p in range(R_gt.shape[1])], axis=1)  # (M, P)
    err[:, 0] = res.rot_err_deg  # the root as scored (its symmetry, if any)
    states = np.stack([np.asarray(s["joint_state"], dtype=np.float64).reshape(-1) for s in samples])  # (M, J)
    state_err = np.abs(np.asarray(res.joint_state_pred, dtype=np.float64) - states)
    limits = np.array([[j.lower, j.upper] for j in spec.joints])  # (J, 2): the instances' URDFs carry the same
    lo, hi = limits[:, 0], limits[:, 1]
    closed = np.all(states <= lo + CLOSED_SPAN * (hi - lo) + 1e-9, axis=1)  # (M,)
    print(f"{args.data}: {len(samples)} samples with visib_fract >= {args.min_visib}; {closed.sum()} shown near closed")
    root_missed = err[:, 0] > MISSED_DEG
    for p, name in enumerate(spec.part_names):
        e = err[:, p]
        missed = e > MISSED_DEG
        line = (f"{name}: mean {e.mean():.2f} deg, median {np.median(e):.2f}, missed {missed.sum()} "
                f"({100 * missed.mean():.1f} %), the misses' share of the mean {e[missed].sum() / max(e.sum(), 1e-12):.2f}, "
                f"mean over the rest {e[~missed].mean():.2f}; misses near closed: {(missed & closed).sum()}")
        joint = next((j for j, js in enumerate(spec.joints) if js.child == p), None)
        if joint is not None:
            bad_state = state_err[:, joint] > STATE_MISS[spec.joints[joint].type]
            line += (f"; with the root missed: {(missed & root_missed).sum()}, with the joint state missed: "
                     f"{(missed & bad_state).sum()}")
        print(line)
        if p > 0:  # a child part the camera hardly sees: its joint state has nothing to go on
            share = np.array([np.mean(np.asarray(s["part_labels"]) == p) for s in samples])
            seen = share >= SEEN_SHARE
            print(f"  {name} {100 * SEEN_SHARE:.0f} % of the cloud or more: n={seen.sum()}, mean {e[seen].mean():.2f} deg, "
                  f"missed {100 * missed[seen].mean():.1f} %; under it: n={(~seen).sum()}, mean "
                  f"{e[~seen].mean() if (~seen).any() else float('nan'):.2f} deg, missed "
                  f"{100 * missed[~seen].mean() if (~seen).any() else float('nan'):.1f} %")
            if joint is not None and (~seen).any():
                # What a part the camera hardly sees can be scored at: its joint state against a
                # guess that ignores the cloud (the split's median state), and its root's error.
                scale, unit = (np.degrees(1.0), "deg") if spec.joints[joint].type == "revolute" else (100.0, "cm")
                guess = np.abs(states[~seen, joint] - np.median(states[:, joint])).mean() * scale
                print(f"  under it: joint state error {state_err[~seen, joint].mean() * scale:.2f} {unit} against "
                      f"{guess:.2f} for the split's median state whatever the cloud; root mean {err[~seen, 0].mean():.2f} "
                      f"deg (median {np.median(err[~seen, 0]):.2f}, over 15 deg {100 * root_missed[~seen].mean():.1f} %), "
                      f"against {err[seen, 0].mean():.2f} where it is seen")
    q = matrix_to_quat(np.einsum("mji,mjk->mik", R_gt[:, 0], R_pred[:, 0]))  # the root's error, object frame
    axis = q[:, :3] / np.maximum(np.linalg.norm(q[:, :3], axis=1, keepdims=True), 1e-12)
    about_z = np.abs(axis[:, 2]) > np.cos(np.radians(10.0))
    angle = rotation_angle_deg(R_pred[:, 0], R_gt[:, 0])
    near = {a: int((root_missed & about_z & (np.abs(angle - a) < 10.0)).sum()) for a in (90, 180)}
    print(f"root misses turned about the object's z: {(root_missed & about_z).sum()} of {root_missed.sum()} "
          f"(by 90 +- 10 deg: {near[90]}, by 180 +- 10 deg: {near[180]})")


if __name__ == "__main__":
    main()
