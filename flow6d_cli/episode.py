"""`flow6d episode`: one headless closed-loop grasp episode, its outcome printed."""
from __future__ import annotations

from flow6d_cli import (SUBCOMMANDS, add_object_arguments, clutter_range, episode_user_object, parse_sampler_steps,
                        tracking_option)

import argparse
import json
from pathlib import Path

from grasping.estimators import ESTIMATORS
from sim.categories import CATEGORIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "episode",
        help=SUBCOMMANDS["episode"],
        description=(
            "Run one headless episode: the Franka Panda picks the object (rigid, scissors, eyeglasses) or opens "
            "it (laptop lid, a drawer, dishwasher door), re-estimating its pose while it acts. Prints the outcome."
        ),
    )
    p.add_argument("--category", required=True, help=f"one of: {', '.join(CATEGORIES)}")
    p.add_argument("--seed", type=int, default=0, help="episode seed: instance, placement, camera, noise (default: 0)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="oracle",
                   help="pose estimator (default: oracle, the simulator's ground truth)")
    p.add_argument("--checkpoints", type=Path, default=None, metavar="DIR",
                   help="folder of <category>.pt checkpoints (default: the shipped assets/checkpoints)")
    p.add_argument("--hypotheses", type=int, default=None, metavar="H",
                   help="checkpoint estimators: resampled runs pooled per estimate (default: the checkpoint's, 3)")
    p.add_argument("--sampler-steps", type=parse_sampler_steps, default=None, metavar="DFM,CFM",
                   help="Flow6D checkpoints: DFM and CFM sampler steps (default: the checkpoint's, 10,10)")
    p.add_argument("--tracking", action=argparse.BooleanOptionalAction, default=None,
                   help="flow6d: re-estimate each view of an object from the view before (perception.tracking), "
                        "cold-starting where the cloud disagrees (the default); --no-tracking: every view from scratch")
    p.add_argument("--disturb", action="store_true", help="displace the object while the arm waits to grasp it")
    add_object_arguments(p, "the episode's object")
    p.add_argument("--clutter", type=clutter_range, default=(0, 0), metavar="K|LO-HI",
                   help="rigid neighbours placed around the object, K or drawn from LO-HI (default: 0)")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording: robot, object, camera, estimates, grasps, plan, phases")
    p.add_argument("--spawn", action="store_true", help="stream the recording to a rerun viewer (needs a display)")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    p.set_defaults(func=run)


class PhasePrinter:
    """Prints each phase of the episode as it ends: name, outcome, simulated seconds, detail."""

    def on_plan(self, plan) -> None:
        print(f"  plan: grasp {plan.candidate.label}, width {plan.candidate.width * 100:.1f} cm", flush=True)

    def on_phase(self, name: str, result) -> None:
        outcome = "ok" if result.ok else result.reason.value
        detail = f"  {result.detail}" if result.detail else ""
        print(f"  {name:12s} {outcome:12s} {result.duration:5.2f} s{detail}", flush=True)


def run(args: argparse.Namespace) -> int:
    import torch

    from grasping.episode import EPISODE_THREADS, EpisodeConfig, ObserverGroup, run_episode
    from grasping.scene import SceneConfig

    torch.set_num_threads(EPISODE_THREADS)  # as in the benchmark's workers: a trial's seed replays it exactly
    # Refuses a bad count before any recording opens.
    config = EpisodeConfig(scene=SceneConfig(clutter=args.clutter, user_object=episode_user_object(args, [args.category])),
                           hypotheses=args.hypotheses,
                           sampler_steps=args.sampler_steps, **tracking_option(args))

    recorder = None
    if args.record is not None or args.spawn:
        from recording import episode_observer

        # Opened before the episode, so a bad path or a missing display fails in one line at once.
        name = f"{args.category} seed {args.seed} [{args.estimator}]" + (" disturbed" if args.disturb else "")
        try:
            recorder = episode_observer(save=args.record, spawn=args.spawn, name=name)
        except OSError as exc:  # e.g. the folder is a file: one line, not a traceback
            raise ValueError(str(exc)) from None
    # Phases as they run; --json prints one object only.
    observer = recorder if args.json else ObserverGroup(PhasePrinter(), recorder)
    try:
        result = run_episode(args.category, args.seed, args.estimator, disturb=args.disturb, observer=observer,
                             config=config,
                             checkpoint_dir=None if args.checkpoints is None else str(args.checkpoints))
    finally:
        if recorder is not None:
            recorder.close()
    if result.reason.value == "bad_input" and not args.json:
        raise ValueError(result.detail)
    if args.json:
        print(json.dumps({"category": args.category, "estimator": args.estimator, **result.to_dict()}))
    else:
        status = "success" if result.success else f"failure ({result.reason.value})"
        print(f"{args.category} seed {args.seed} [{args.estimator}]: {status}: {result.detail}")
        print(f"  sim {result.info.get('sim_time', 0.0):.1f} s, wall {result.timings.get('total', 0.0):.1f} s")
        if args.record is not None:
            print(f"recording: {args.record}")
    if result.reason.value == "bad_input":
        return 2
    return 0 if result.success else 1
