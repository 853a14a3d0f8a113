"""`flow6d benchmark`: success rates of seeded episodes per category (or, `--task declutter`, of clearing
cluttered tables), as JSON and a JSON-lines log."""
from __future__ import annotations

from flow6d_cli import (SUBCOMMANDS, add_object_arguments, clutter_range, episode_user_object, parse_sampler_steps,
                        tracking_option)

import argparse
import json
from pathlib import Path

from tqdm import tqdm

from grasping.estimators import ESTIMATORS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "benchmark",
        help=SUBCOMMANDS["benchmark"],
        description=(
            "Run N seeded headless episodes per category with one estimator and write success rates with "
            "Wilson 95% intervals and failure reasons. The same --seed gives the same results."
        ),
    )
    p.add_argument("--task", choices=("episodes", "declutter"), default="episodes",
                   help="'episodes': N single-object episodes per category (pick or open, by category); "
                        "'declutter': clear tables of --objects rigid objects, --rounds times, and report grasp "
                        "success (GSR) and declutter rate (DR) (default: episodes)")
    p.add_argument("--categories", default="all", help="'all' or a comma-separated list (default: all)")
    p.add_argument("--episodes", type=int, default=50, help="episodes per category (default: 50)")
    p.add_argument("--rounds", type=int, default=100, help="declutter: rounds (default: 100)")
    p.add_argument("--objects", type=int, default=5, help="declutter: objects per round (default: 5)")
    p.add_argument("--toppled-fraction", type=float, default=None, metavar="F",
                   help="declutter: probability that an object is dropped toppled (default: the hard world's, 0.3)")
    p.add_argument("--all-boxes", action="store_true",
                   help="declutter: draw every test box, also those too wide for the hand lying flat "
                        "(default: boxes that fit it in every resting pose)")
    p.add_argument("--seed", type=int, default=0, help="benchmark seed (default: 0)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="oracle", help="pose estimator (default: oracle)")
    p.add_argument("--checkpoints", type=Path, default=None, metavar="DIR",
                   help="folder of <category>.pt checkpoints (default: the shipped assets/checkpoints)")
    p.add_argument("--hypotheses", type=int, default=None, metavar="H",
                   help="checkpoint estimators: resampled runs pooled per estimate (default: the checkpoint's, 3)")
    p.add_argument("--sampler-steps", type=parse_sampler_steps, default=None, metavar="DFM,CFM",
                   help="Flow6D checkpoints: DFM and CFM sampler steps (default: the checkpoint's, 10,10)")
    p.add_argument("--tracking", action=argparse.BooleanOptionalAction, default=None,
                   help="flow6d: re-estimate each view of an object from the view before (perception.tracking), "
                        "cold-starting where the cloud disagrees (the default); --no-tracking: every view from scratch")
    p.add_argument("--json", type=Path, required=True, metavar="OUT", help="summary JSON file")
    p.add_argument("--log", type=Path, default=None, metavar="FILE.jsonl",
                   help="one JSON line per trial, appended as trials finish; rerunning the same command "
                        "resumes from it (default: OUT with .jsonl)")
    p.add_argument("--workers", type=int, default=1, help="episode (declutter: round) processes (default: 1)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes (rounds) as Ray tasks: on a local Ray without ADDRESS, else on the "
                        "cluster at ADDRESS (pip install -e \".[ray]\"); replaces --workers")
    p.add_argument("--disturb", action="store_true", help="displace objects mid-episode")
    add_object_arguments(p, "the object of every episode (one category)")
    p.add_argument("--clutter", type=clutter_range, default=(0, 0), metavar="K|LO-HI",
                   help="episodes: rigid neighbours around each object, K or drawn from LO-HI per episode, "
                        "e.g. 2-4 for opening amid clutter (default: 0)")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR",
                   help="write success-rate charts (PNG, Wilson 95%% intervals, failures by reason) to DIR")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.rrd",
                   help="write each category's running success rate as a rerun scalar series")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.task == "declutter":
        return run_declutter(args)
    if args.all_boxes:
        raise ValueError("--all-boxes is a declutter setting: add --task declutter.")
    from grasping.benchmark import benchmark, parse_categories

    categories = parse_categories(args.categories)
    if args.episodes < 1:
        raise ValueError(f"--episodes must be at least 1. Got {args.episodes}.")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {args.workers}.")
    from grasping.episode import EpisodeConfig
    from grasping.scene import SceneConfig

    config = EpisodeConfig(scene=SceneConfig(clutter=args.clutter, user_object=episode_user_object(args, categories)),
                           hypotheses=args.hypotheses,
                           sampler_steps=args.sampler_steps, **tracking_option(args))
    log = args.log if args.log is not None else args.json.with_suffix(".jsonl")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(categories) * args.episodes, unit="episode", desc=f"benchmark {args.estimator}") as bar:
        def progress(line: dict) -> None:
            bar.update(1)
            bar.set_postfix_str(f"{line['category']} {'ok' if line['success'] else line['reason']}")

        summary = benchmark(categories, args.episodes, args.seed, args.estimator, workers=args.workers, ray=args.ray,
                            disturb=args.disturb, log_path=log, progress=progress, config=config,
                            checkpoint_dir=None if args.checkpoints is None else str(args.checkpoints))
    tmp = args.json.with_name(f".{args.json.name}.tmp")
    tmp.write_text(json.dumps(summary, indent=1) + "\n")
    tmp.replace(args.json)  # a kill while writing leaves the old JSON (or none), never half of one
    print(f"{'category':11s} successes, rate, [Wilson 95 % interval], failures by reason")
    for c, row in summary["per_category"].items():
        fails = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "-"
        print(f"{c:11s} {row['successes']:3d}/{row['episodes']:<3d} {row['success_rate']:5.1f}%  "
              f"[{row['ci95'][0]:5.1f}, {row['ci95'][1]:5.1f}]  failures: {fails}")
    o = summary["overall"]
    print(f"{'overall':11s} {o['successes']:3d}/{o['episodes']:<3d} {o['success_rate']:5.1f}%")
    print(f"wrote {args.json} and {log}")
    if args.plots is not None:
        from grasping.plots import plot_benchmark

        for path in plot_benchmark(summary, args.plots):
            print(f"plot: {path}")
    if args.record is not None:
        from recording import log_benchmark_trials, open_recorder

        trials = [json.loads(line) for line in Path(log).read_text().splitlines() if line.strip()]
        with open_recorder(save=args.record, name=f"benchmark {args.estimator}", kind="benchmark") as rec:
            log_benchmark_trials(rec, trials)
        print(f"recording: {args.record}")
    return 0


def run_declutter(args: argparse.Namespace) -> int:
    """`--task declutter`: the rounds, the summary JSON and one log line per round."""
    import dataclasses

    from grasping.declutter import RIGID, DeclutterConfig, declutter
    from grasping.episode import EpisodeConfig

    if args.rounds < 1:
        raise ValueError(f"--rounds must be at least 1. Got {args.rounds}.")
    import torch

    torch.set_num_threads(1)  # as a benchmark worker: the IK and the estimator are small, threads only contend
    if args.disturb or args.plots is not None or args.record is not None:
        raise ValueError("--task declutter runs without --disturb, --plots or --record.")
    if args.workers < 1:
        raise ValueError(f"--workers must be at least 1. Got {args.workers}.")
    categories = RIGID if args.categories == "all" else tuple(c.strip() for c in args.categories.split(",") if c.strip())
    config = DeclutterConfig(objects=args.objects, categories=categories, fit_gripper=not args.all_boxes,
                             episode=EpisodeConfig(hypotheses=args.hypotheses, sampler_steps=args.sampler_steps,
                                                   **tracking_option(args)))
    if args.toppled_fraction is not None:
        config = dataclasses.replace(config, clutter=dataclasses.replace(config.clutter,
                                                                         toppled_fraction=args.toppled_fraction))
    log = args.log if args.log is not None else args.json.with_suffix(".jsonl")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    with tqdm(total=args.rounds, unit="round", desc=f"declutter {args.estimator}") as bar:
        def progress(line: dict) -> None:
            bar.update(1)
            bar.set_postfix_str(f"{len(line['removed'])}/{len(line['placed'])} removed, {line['end']}")

        summary = declutter(args.rounds, args.seed, args.estimator, config=config, log_path=log, progress=progress,
                            checkpoint_dir=None if args.checkpoints is None else str(args.checkpoints),
                            workers=args.workers, ray=args.ray)
    tmp = args.json.with_name(f".{args.json.name}.tmp")
    tmp.write_text(json.dumps(summary, indent=1) + "\n")
    tmp.replace(args.json)

    def pct(rate: float | None) -> str:
        return "    -" if rate is None else f"{rate:5.1f}%"

    print(f"{'category':8s} GSR and DR: count, rate (overall: [Wilson 95 % interval]), failures by reason")
    for c, row in summary["per_category"].items():
        fails = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "-"
        print(f"{c:8s} GSR {row['successes']:3d}/{row['attempts']:<3d} {pct(row['gsr'])}  "
              f"DR {row['removed']:3d}/{row['placed']:<3d} {pct(row['dr'])}  failures: {fails}")
    print(f"{'overall':8s} GSR {summary['successes']}/{summary['attempts']} {pct(summary['gsr'])} "
          f"[{summary['gsr_ci95'][0]:.1f}, {summary['gsr_ci95'][1]:.1f}]  DR {summary['removed']}/{summary['placed']} "
          f"{pct(summary['dr'])} [{summary['dr_ci95'][0]:.1f}, {summary['dr_ci95'][1]:.1f}]  rounds ended: "
          + ", ".join(f"{k} {v}" for k, v in summary["ends"].items()))
    print(f"wrote {args.json} and {log}")
    return 0
