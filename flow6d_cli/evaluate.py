"""`flow6d evaluate`: score a checkpoint on a held-out dataset."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate a checkpoint on a dataset: pose accuracy, size error, per-stage latency",
        description=(
            "Run a checkpoint over a dataset and report rotation / translation errors, the 5deg2cm ... "
            "10deg5cm accuracies, GT-in-top-N rates, size error and median batch-1 latency per stage. "
            "The checkpoint knows its model: a regression checkpoint evaluates the regression baseline."
        ),
    )
    p.add_argument("--checkpoint", type=Path, required=True, help="a .pt written by flow6d train")
    p.add_argument("--data", type=Path, required=True, help="dataset folder (use --split test data)")
    p.add_argument("--json", type=Path, default=None, help="write the report here")
    p.add_argument("--predictions", type=Path, default=None,
                   help="write R_pred (M,P,3,3) and t_pred (M,P,3) in dataset order to this .npz")
    p.add_argument("--estimator", choices=("flow6d", "stage1"), default="flow6d",
                   help="flow6d: both stages; stage1: anchor bin centres only (Flow6D checkpoints)")
    p.add_argument("--top-n", type=int, default=None, help="top-N bins for the residual prior (default: checkpoint's)")
    p.add_argument("--max-samples", type=int, default=0, help="evaluate the first N samples only (0: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the stochastic samplers (default: 0)")
    p.add_argument("--plots", type=Path, default=None, help="write error-CDF plots (PNG) to this folder")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from perception.estimator import Flow6DEstimator
    from perception.evaluate import evaluate, format_table, plot_error_cdfs, write_json, write_predictions
    from sim.dataset import load

    if args.threads:
        torch.set_num_threads(args.threads)
    if not args.checkpoint.is_file():
        raise FileNotFoundError(f"no checkpoint at {args.checkpoint}")
    estimator = Flow6DEstimator.from_checkpoint(args.checkpoint)
    data = load(args.data)
    if data.category != estimator.category:
        raise ValueError(f"{args.checkpoint} is a {estimator.category!r} model but {args.data} holds {data.category!r}")
    kind = "regression" if estimator.model_type == "regression" else args.estimator
    if kind == "regression" and args.estimator == "stage1":
        raise ValueError("--estimator stage1 needs a Flow6D checkpoint; this one is a regression baseline")
    result = evaluate(estimator, data, kind=kind, top_n=args.top_n, max_samples=args.max_samples,
                      seed=args.seed, progress=True)
    print(format_table(result.report))
    if args.json:
        write_json(result.report, args.json)
    if args.predictions:
        write_predictions(result, args.predictions)
    if args.plots:
        for path in plot_error_cdfs(result, args.plots):
            print(f"plot: {path}")
    return 0
