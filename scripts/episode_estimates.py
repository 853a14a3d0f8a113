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

    PYTHONPATH=. python scripts/episode_estimates.py --category dishwasher --log runs/tracking-episodes-dishwasher/tracked.jsonl \
        --trials 19 22 29 32 --checkpoints assets/checkpoints --tracking --trace

`--trials` picks the log's trials by index instead of the first `--episodes`. The scenes run as
the log's did with the object pushed (`--disturb` in its run record); `--clutter K|LO-HI` places
the neighbours a `--clutter` benchmark had (the log keeps only a digest of its episode config). `--tracking` runs
each scene twice, from scratch and with the episode's tracking (`EpisodeConfig(tracking=True)`),
and scores each mode's estimates (`--prior-dims` overrides the checkpoint's tracking setting);
`--trace` also prints every estimate in order: the phase it
followed, whether it was tracked (T) or cold-started (c), the true joint state and each error.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from flow6d_cli import clutter_range
from grasping.episode import EPISODE_THREADS, EpisodeConfig, run_episode
from grasping.estimators import TrackingEstimator, make_estimator
from grasping.scene import SceneConfig
from perception.config import PRIOR_DIM_NAMES
from perception.metrics import axis_errors_deg, line_distances
from perception.tracking import TrackingConfig
from sim.geometry import rotation_angle_deg


class EstimateLog:
    """Episode observer: (truth, estimate, grasped) for every estimate."""

    def __init__(self, estimator=None) -> None:
        self.rows: list[tuple] = []
        self.truth = None
        self.grasped = False
        self.phase = "start"
        self.estimator = estimator  # a TrackingEstimator: its tracked_views tell a tracked view
        self.tracked_before = 0

    def on_observation(self, obs) -> None:
        self.truth = obs.truth

    def on_phase(self, name: str, result) -> None:
        self.phase = name
        if name == "close" or name.startswith("actuate"):
            self.grasped = True

    def on_estimate(self, raw, west) -> None:
        count = getattr(self.estimator, "tracked_views", 0)
        tracked, self.tracked_before = count > self.tracked_before, count
        if self.truth is not None:
            self.rows.append((self.truth, west, self.grasped, self.phase, tracked))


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


def _state(truth) -> str:
    """Joint 0's true state (deg or cm), or "-" for a rigid object."""
    if not len(truth.joint_type):
        return "-"
    scale, unit = (np.degrees(1.0), "deg") if truth.joint_type[0] == "revolute" else (100.0, "cm")
    return f"{truth.joint_state[0] * scale:.1f}{unit}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--log", type=Path, required=True, help="a flow6d benchmark JSON-lines log (its scenes' seeds)")
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--checkpoints", nargs="+", required=True, help="checkpoint folders holding CATEGORY.pt")
    ap.add_argument("--trials", type=int, nargs="+", help="the log's trial indices to replay (default: the first --episodes)")
    ap.add_argument("--tracking", action="store_true", help="run each scene from scratch and tracked")
    ap.add_argument("--trace", action="store_true", help="print every estimate")
    ap.add_argument("--clutter", type=clutter_range, default=(0, 0), metavar="K|LO-HI",
                    help="the neighbours the log's benchmark placed (its --clutter; default: none)")
    ap.add_argument("--prior-dims", choices=PRIOR_DIM_NAMES, default=None,
                    help="tracked views take the prior's bins in these (default: the checkpoint's)")
    args = ap.parse_args()
    if not args.log.is_file():
        raise SystemExit(f"episode_estimates: no benchmark log at {args.log}.")
    rows = sorted((json.loads(line) for line in args.log.read_text().splitlines() if line.strip()), key=lambda r: r["index"])
    by_index = {int(r["index"]): int(r["seed"]) for r in rows if r["category"] == args.category}
    if not by_index:
        raise SystemExit(f"episode_estimates: {args.log} has no {args.category} episodes.")
    if args.trials:
        missing = sorted(set(args.trials) - set(by_index))
        if missing:
            raise SystemExit(f"episode_estimates: {args.log} has no {args.category} trials {missing}.")
        seeds = [by_index[i] for i in args.trials]
    else:
        seeds = list(by_index.values())[:args.episodes]
    for folder in args.checkpoints:
        if not (Path(folder) / f"{args.category}.pt").is_file():
            raise SystemExit(f"episode_estimates: no {args.category}.pt in {folder}.")
    disturb = bool(rows[0].get("run", {}).get("disturb", False))
    torch.set_num_threads(EPISODE_THREADS)
    outcomes = {}
    # Without --tracking every view from scratch: the estimates' own errors, not a tracker's running mean.
    runs = [(folder, tracking) for folder in args.checkpoints for tracking in ((False, True) if args.tracking else (False,))]
    for folder, tracking in runs:
        name = f"{folder}, {'tracked' if tracking else 'from scratch'}" if args.tracking else folder
        per_phase: dict[bool, list[dict[str, float]]] = {False: [], True: []}
        outcomes[name] = []
        for seed in seeds:
            config = EpisodeConfig(tracking=tracking, scene=SceneConfig(clutter=args.clutter))
            estimator = make_estimator("flow6d", args.category, folder, **config.estimator_options())
            if tracking and args.prior_dims is not None:
                estimator = TrackingEstimator(estimator.model, config=TrackingConfig(prior_dims=args.prior_dims),
                                              hypotheses=config.hypotheses)
            log = EstimateLog(estimator)
            result = run_episode(args.category, seed, estimator, disturb=disturb, observer=log, config=config)
            outcomes[name].append("ok" if result.success else result.reason.value)
            if args.trace:
                print(f"{name}, seed {seed}: {result.reason.value}: {result.detail}")
            for truth, est, grasped, phase, tracked in log.rows:
                errs = errors(truth, est)
                per_phase[grasped].append(errs)
                if args.trace:
                    print(f"  {phase:>14s} {'T' if tracked else 'c'} joint 0 at {_state(truth):>7s}  "
                          + "  ".join(f"{k} {v:5.2f}" for k, v in errs.items()))
        print(f"{name}: {len(seeds)} scenes" + (", the object pushed" if disturb else ""))
        for grasped, errs in per_phase.items():
            if not errs:
                continue
            print(f"  {'from the first grasp on' if grasped else 'before the first grasp'}: {len(errs)} estimates")
            for key in errs[0]:
                v = np.array([e[key] for e in errs])
                gross = 5.0 if "(cm)" in key else 15.0
                print(f"    {key:<24s} mean {v.mean():7.2f}  median {np.median(v):7.2f}  over {gross:g}: {100 * np.mean(v > gross):5.1f} %")
    print("outcomes per scene (seed: " + ", ".join(outcomes) + ")")
    for i, seed in enumerate(seeds):
        print(f"  {seed}: " + ", ".join(outcomes[name][i] for name in outcomes))


if __name__ == "__main__":
    main()
