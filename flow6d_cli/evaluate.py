"""`flow6d evaluate`: score a checkpoint on a held-out dataset."""
from __future__ import annotations

from flow6d_cli import SUBCOMMANDS, parse_sampler_steps

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from perception.estimator import Flow6DEstimator
    from recording import RecorderLike

# Each recorded sample carries its full DFM and CFM traces, so recording everything is heavy.
RECORD_SAMPLES = 20


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help=SUBCOMMANDS["evaluate"],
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
    p.add_argument("--hypotheses", type=int, default=None, metavar="H",
                   help="resampled runs pooled per cloud (default: the checkpoint's, 3; 1 = one run, as in the paper)")
    p.add_argument("--sampler-steps", type=parse_sampler_steps, default=None, metavar="DFM,CFM",
                   help="run the DFM and CFM samplers with this many steps instead of the checkpoint's "
                        "(the paper: 10,10), e.g. 3,2; Flow6D checkpoints")
    p.add_argument("--max-samples", type=int, default=0, help="evaluate the first N samples only (0: all)")
    p.add_argument("--perturb", choices=("occluding-edge", "stray-points"), default=None,
                   help="perturb every cloud first: a straight edge hides 20-40%% of it, or 2%% of its points "
                        "become strays (seeded by --seed; see perception/perturb.py)")
    p.add_argument("--min-visib", type=float, default=None, metavar="F",
                   help="score only objects whose visible fraction (visib_fract) is at least F, e.g. 0.3")
    p.add_argument("--preprocess", action="append", default=[], metavar="FIELD=VALUE",
                   help="clean clouds differently from the checkpoint, without retraining: "
                        "support_margin=METRES or outlier_factor=F (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the stochastic samplers (default: 0)")
    p.add_argument("--plots", type=Path, default=None, help="write error-CDF plots (PNG) to this folder")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--record", type=Path, default=None, metavar="FILE.rrd",
                   help="also write a rerun recording: ground truth, estimate and the estimator's internals")
    p.add_argument("--record-samples", type=int, default=RECORD_SAMPLES, metavar="K",
                   help=f"record the first K evaluated samples only (default: {RECORD_SAMPLES}; 0: all)")
    p.add_argument("--spawn", action="store_true", help="stream the recording to a rerun viewer (needs a display)")
    p.set_defaults(func=run)


def parse_preprocessing(items: Sequence[str]) -> dict[str, float]:
    """["outlier_factor=4", ...] -> {"outlier_factor": 4.0}; a one-line error for anything else."""
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"--preprocess needs FIELD=NUMBER, e.g. outlier_factor=4. Got {item!r}.")
    return out


def run(args: argparse.Namespace) -> int:
    import torch

    from perception.config import PREPROCESSING_FIELDS
    from perception.estimator import Flow6DEstimator
    from perception.evaluate import VisibleSubset, evaluate, format_table, plot_error_cdfs, write_json, write_predictions
    from sim.dataset import load

    if args.record_samples < 0:
        raise ValueError(f"--record-samples must be >= 0. Got {args.record_samples}.")
    if args.threads:
        torch.set_num_threads(args.threads)
    if not args.checkpoint.is_file():
        raise FileNotFoundError(f"no checkpoint at {args.checkpoint}")
    estimator = Flow6DEstimator.from_checkpoint(args.checkpoint)
    if args.preprocess:
        estimator.set_preprocessing(**parse_preprocessing(args.preprocess))
    if args.sampler_steps is not None:
        estimator.set_sampler_steps(*args.sampler_steps)
    data = load(args.data)
    if data.category != estimator.category:
        raise ValueError(f"{args.checkpoint} is a {estimator.category!r} model but {args.data} holds {data.category!r}")
    if args.min_visib is not None:
        data = VisibleSubset(data, args.min_visib)
        if len(data) == 0:
            raise ValueError(f"no sample of {args.data} has visib_fract >= {args.min_visib}.")
    if args.perturb is not None:
        from perception.perturb import PerturbedSamples

        data = PerturbedSamples(data, args.perturb, args.seed)
    kind = "regression" if estimator.model_type == "regression" else args.estimator
    if kind == "regression" and args.estimator == "stage1":
        raise ValueError("--estimator stage1 needs a Flow6D checkpoint; this one is a regression baseline")
    recorder = None
    if args.record is not None or args.spawn:
        from recording import open_recorder

        # Opened before the evaluation so that an unwritable file fails before the long part.
        recorder = open_recorder(save=args.record, spawn=args.spawn, name=f"evaluate {estimator.category} {kind}",
                                 kind="evaluate")
    try:
        result = evaluate(estimator, data, kind=kind, top_n=args.top_n, max_samples=args.max_samples,
                          seed=args.seed, progress=True, hypotheses=args.hypotheses)
        enc = estimator.config.encoder
        result.report.update(perturbation=args.perturb, min_visib=args.min_visib, sampler_steps=estimator.sampler_steps,
                             preprocessing={name: getattr(enc, name) for name in PREPROCESSING_FIELDS})
        print(format_table(result.report))
        if args.json:
            write_json(result.report, args.json)
        if args.predictions:
            write_predictions(result, args.predictions)
        if args.plots:
            for path in plot_error_cdfs(result, args.plots):
                print(f"plot: {path}")
        if recorder is not None:
            record_estimates(recorder, estimator, data, kind, args, result.report["num_samples"])
    finally:
        if recorder is not None:
            recorder.close()
    if args.record is not None:
        print(f"recording: {args.record}")
    return 0


def record_estimates(recorder: RecorderLike, estimator: Flow6DEstimator, data: Sequence[Mapping[str, Any]],
                     kind: str, args: argparse.Namespace, num_samples: int) -> None:
    """Re-estimate the first `--record-samples` samples with traces and log them.

    Runs after `evaluate` and apart from it, so recording changes no reported number. Each sample
    is estimated alone with seed `--seed + i`, exactly as `evaluate`'s batch-1 latency pass does,
    so the recorded estimate is reproducible; the accuracy figures come from the batched pass,
    whose random draws differ, so a recorded error can differ from that sample's scored one.
    """
    from tqdm import tqdm

    from recording import log_estimate
    from sim.categories import get_category

    part_names = list(get_category(estimator.category).part_names)
    count = num_samples if args.record_samples == 0 else min(args.record_samples, num_samples)
    for i in tqdm(range(count), desc="record", leave=False):
        sample = data[i]
        pose = estimator.estimate(sample["points"], T_world_cam=sample.get("T_world_cam"), top_n=args.top_n,
                                  stage1_only=kind == "stage1", return_trace=True, seed=args.seed + i,
                                  hypotheses=args.hypotheses)
        log_estimate(recorder, pose, i, sample=sample, part_names=part_names)
