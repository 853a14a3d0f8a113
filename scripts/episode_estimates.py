"""How good the estimates are inside episodes, not on a test set: checkpoints side by side.

    PYTHONPATH=. python scripts/episode_estimates.py --category dishwasher --log runs/dish50-shipped-head.jsonl \
        --episodes 12 --checkpoints assets/checkpoints runs/occl/dishwasher-stream

Replays the first `--episodes` scenes of a benchmark's JSON-lines log (their `seed`) with each
checkpoint folder, and scores every estimate the episode makes against the simulator's truth at
that moment: the root part's rotation and position, and for articulated objects every joint's
state (deg or cm), axis (deg) and origin (the distance between the estimated and the true
axis lines, cm). Estimates are split by whether the hand has closed on the target yet (before: the views the
first plan comes from; from then on: re-estimates with the hand in view, which the opening loop
tracks the joint with, and a regrasp's views). Prints the means and the share of estimates over 15 deg or 5 cm,
then each checkpoint's outcome per scene.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from grasping.episode import EPISODE_THREADS, EpisodeConfig, run_episode
from perception.metrics import axis_errors_deg, line_distances
from sim.geometry import rotation_angle_deg


class EstimateLog:
    """Episode observer: (truth, estimate, grasped) for every estimate."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.truth = None
        self.grasped = False

    def on_observation(self, obs) -> None:
        self.truth = obs.truth

    def on_phase(self, name: str, result) -> None:
        if name == "close" or name.startswith("actuate"):
            self.grasped = True

    def on_estimate(self, raw, west) -> None:
        if self.truth is not None:
            self.rows.append((self.truth, west, self.grasped))


def errors(truth, est) -> dict[str, float]:
    """One estimate against the truth (world frame)."""
    out = {"root rot (deg)": float(rotation_angle_deg(est.T_world_part[0, :3, :3], truth.T_world_part[0, :3, :3])),
           "root pos (cm)": float(np.linalg.norm(est.T_world_part[0, :3, 3] - truth.T_world_part[0, :3, 3]) * 100)}
    for j, kind in enumerate(truth.joint_type):
        scale, unit = (np.degrees(1.0), "deg") if kind == "revolute" else (100.0, "cm")
        out[f"joint {j} state ({unit})"] = float(abs(est.joint_state[j] - truth.joint_state[j]) * scale)
        out[f"joint {j} axis (deg)"] = float(axis_errors_deg(est.joint_axis[j][None], truth.joint_axis[j][None])[0])
        out[f"joint {j} origin (cm)"] = float(line_distances(est.joint_origin[j][None], est.joint_axis[j][None],
                                                             truth.joint_origin[j][None], truth.joint_axis[j][None])[0] * 100)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--log", type=Path, required=True, help="a flow6d benchmark JSON-lines log (its scenes' seeds)")
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--checkpoints", nargs="+", required=True, help="checkpoint folders holding CATEGORY.pt")
    args = ap.parse_args()
    if not args.log.is_file():
        raise SystemExit(f"episode_estimates: no benchmark log at {args.log}.")
    rows = sorted((json.loads(line) for line in args.log.read_text().splitlines() if line.strip()), key=lambda r: r["index"])
    seeds = [int(r["seed"]) for r in rows if r["category"] == args.category][:args.episodes]
    if not seeds:
        raise SystemExit(f"episode_estimates: {args.log} has no {args.category} episodes.")
    for folder in args.checkpoints:
        if not (Path(folder) / f"{args.category}.pt").is_file():
            raise SystemExit(f"episode_estimates: no {args.category}.pt in {folder}.")
    torch.set_num_threads(EPISODE_THREADS)
    outcomes = {}
    for folder in args.checkpoints:
        per_phase: dict[bool, list[dict[str, float]]] = {False: [], True: []}
        outcomes[folder] = []
        for seed in seeds:
            log = EstimateLog()
            # Every view from scratch: the estimates' own errors, not a tracker's running mean.
            result = run_episode(args.category, seed, "flow6d", observer=log, checkpoint_dir=folder,
                                 config=EpisodeConfig(tracking=False))
            outcomes[folder].append("ok" if result.success else result.reason.value)
            for truth, est, grasped in log.rows:
                per_phase[grasped].append(errors(truth, est))
        print(f"{folder}: {len(seeds)} scenes")
        for grasped, errs in per_phase.items():
            if not errs:
                continue
            print(f"  {'from the first grasp on' if grasped else 'before the first grasp'}: {len(errs)} estimates")
            for key in errs[0]:
                v = np.array([e[key] for e in errs])
                gross = 5.0 if "(cm)" in key else 15.0
                print(f"    {key:<24s} mean {v.mean():7.2f}  median {np.median(v):7.2f}  over {gross:g}: {100 * np.mean(v > gross):5.1f} %")
    print("outcomes per scene (seed: " + ", ".join(f"{f}" for f in args.checkpoints) + ")")
    for i, seed in enumerate(seeds):
        print(f"  {seed}: " + ", ".join(outcomes[f][i] for f in args.checkpoints))


if __name__ == "__main__":
    main()
