"""The paper's bins x anchors ablation on one category: K in {24, 36, 60, 100} by N in {1, 3, 5, 10}.

    python -m tools.ablation --train data/box-train --test data/box-test --out runs/ablation-box \\
        --minutes 8 [--bins 24 36 60 100] [--top-n 1 3 5 10] [--threads 1]

One Flow6D model is trained per K (`OUT/K{K}.pt`, the same seed, data and time budget for each,
resumable: rerun the command and finished runs are kept); every N is an inference-time choice on
that model (the CFM is trained with the default top-5 mixture). Writes `OUT/ablation.json` and
prints a markdown table per (K, N) of the GT-in-top-N rates, the mean rotation and translation
errors and 5deg2cm / 10deg5cm; N = "--" is stage 1 alone (the top bin's centre), as in the paper.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from perception.config import TrainConfig, apply_overrides
from perception.estimator import Flow6DEstimator
from perception.evaluate import evaluate, write_json

DEFAULT_BINS: tuple[int, ...] = (24, 36, 60, 100)
DEFAULT_TOP_N: tuple[int, ...] = (1, 3, 5, 10)
COLUMNS: tuple[str, ...] = ("gt_in_topn_rot", "gt_in_topn_trans", "rot_err_deg_mean", "trans_err_cm_mean", "acc_5deg2cm",
                            "acc_10deg5cm")


def train_config(train_dir: str, out: Path, num_bins: int, minutes: float, seed: int,
                 overrides: tuple[str, ...] = (), max_steps: int = 0) -> TrainConfig:
    """A Flow6D training config for `train_dir`'s category with K = num_bins (the category's point
    budget), plus `--set`-style overrides."""
    from sim.categories import get_category
    from sim.dataset import load

    category = load(train_dir).category
    spec = get_category(category)
    base = TrainConfig(data_dir=train_dir, out=str(out), model="flow6d", minutes=minutes, seed=seed, progress=False,
                       max_steps=max_steps).to_dict()
    base["flow6d"].update(category=category, num_parts=spec.num_parts, num_joints=spec.num_joints)
    base["flow6d"]["encoder"]["num_points"] = spec.num_points
    return TrainConfig.from_dict(apply_overrides(base, [*overrides, f"flow6d.bins.num_bins={num_bins}"]))


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = "| K | N | " + " | ".join(COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for r in rows:
        cells = [f"{r['metrics'][c]:.1f}" if r["metrics"].get(c) is not None else "-" for c in COLUMNS]
        lines.append(f"| {r['num_bins']} | {r['top_n'] or '--'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(train_dir: str, test_dir: str, out_dir: Path, minutes: float, bins: tuple[int, ...], top_ns: tuple[int, ...],
        seed: int = 0, max_samples: int = 400, overrides: tuple[str, ...] = (), max_steps: int = 0,
        hypotheses: int = 1) -> dict[str, Any]:
    """Train one model per K (resuming), evaluate every N; returns the JSON-able result.

    `hypotheses` runs are pooled per cloud (default 1: one run, as in the paper's table).
    """
    from perception.train import train
    from sim.dataset import load

    if max(top_ns) > min(bins):
        raise ValueError(f"every N must be at most every K. Got N up to {max(top_ns)} with K down to {min(bins)}.")
    out_dir.mkdir(parents=True, exist_ok=True)
    test = load(test_dir)
    rows: list[dict[str, Any]] = []
    runs: dict[str, Any] = {}
    for K in bins:
        res = train(train_config(train_dir, out_dir / f"K{K}.pt", K, minutes, seed, overrides, max_steps))
        runs[str(K)] = {"steps": res.steps, "elapsed_s": res.elapsed_s, "s_per_step": res.s_per_step}
        est = Flow6DEstimator.from_checkpoint(res.checkpoint)
        # "--": stage 1 alone (the top bin's centre, no CFM), as in the paper's table.
        for N in (None, *top_ns):
            kind = "stage1" if N is None else "flow6d"
            r = evaluate(est, test, kind=kind, top_n=N, max_samples=max_samples, latency_samples=0, seed=seed,
                         hypotheses=hypotheses)
            metrics = {c: r.report["metrics"].get(c) for c in COLUMNS}
            if N is None:
                metrics["gt_in_topn_rot"] = metrics["gt_in_topn_trans"] = None
            rows.append({"num_bins": K, "top_n": N, "metrics": metrics})
            print(markdown_table(rows[-1:]).splitlines()[-1], flush=True)
    result = {"category": test.category, "minutes_per_model": minutes, "seed": seed, "hypotheses": hypotheses,
              "train": runs, "rows": rows,
              "test_samples": min(max_samples, len(test)) if max_samples else len(test)}
    write_json(result, out_dir / "ablation.json")
    return result


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True, help="training dataset folder")
    ap.add_argument("--test", required=True, help="held-out dataset folder")
    ap.add_argument("--out", required=True, help="folder for the per-K checkpoints and ablation.json")
    ap.add_argument("--minutes", type=float, default=8.0, help="training budget per K (default: 8)")
    ap.add_argument("--bins", type=int, nargs="+", default=list(DEFAULT_BINS))
    ap.add_argument("--top-n", type=int, nargs="+", default=list(DEFAULT_TOP_N))
    ap.add_argument("--samples", type=int, default=400, help="test samples to score (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hypotheses", type=int, default=1, help="pooled runs per cloud (default: 1, as in the paper)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="training config override (repeatable)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        result = run(args.train, args.test, Path(args.out), args.minutes, tuple(args.bins), tuple(args.top_n),
                     args.seed, args.samples, tuple(args.set), hypotheses=args.hypotheses)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"ablation: {e}") from None
    print(markdown_table(result["rows"]))
    print(json.dumps(result["train"]))


if __name__ == "__main__":
    main()
