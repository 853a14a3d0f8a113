"""`flow6d train`: train Flow6D (or the regression baseline) for one category."""
from __future__ import annotations

from flow6d_cli import SUBCOMMANDS

import argparse
from pathlib import Path

from perception.config import TrainConfig, apply_overrides
from sim.categories import CATEGORIES, get_category
from sim.dataset import read_manifest


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help=SUBCOMMANDS["train"],
        description=(
            "Train one category's estimator: lr 5e-4 with cosine decay over the time budget, batch 128, "
            "periodic atomic checkpoints; rerunning the same command resumes. Loss curves go to CKPT's "
            "stem + .loss.csv, resume state to CKPT + .state."
        ),
    )
    p.add_argument("--category", required=True, help=f"one of: {', '.join(CATEGORIES)}")
    p.add_argument("--data", type=Path, required=True, nargs="+",
                   help="training dataset folder(s) of the category (flow6d generate); several are trained on "
                        "together, e.g. single and hard scenes")
    p.add_argument("--out", type=Path, required=True, help="checkpoint path, e.g. assets/checkpoints/mug.pt")
    p.add_argument("--model", choices=("flow6d", "regression"), default="flow6d",
                   help="flow6d (two-stage flow matching) or the regression baseline (default: flow6d)")
    p.add_argument("--minutes", type=float, default=10.0, help="training time budget (default: 10)")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many steps (0: no limit)")
    p.add_argument("--batch-size", type=int, default=128, help="batch size (default: 128, as in the paper)")
    p.add_argument("--seed", type=int, default=0, help="seed of initialization and batching (default: 0)")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default: cpu)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. --set flow6d.dfm.loss=ce (repeatable)")
    p.add_argument("--init-from", type=Path, default=None, metavar="CKPT",
                   help="fine-tune: start from this checkpoint's weights and model config (same category, "
                        "model and training data); --set then changes what differs, e.g. the loss")
    p.add_argument("--init-new-bins", action="store_true",
                   help="with --init-from: take the bins this run's data gives (e.g. hard-scene data spans "
                        "wider translations) instead of refusing a source with other bins")
    p.add_argument("--stream", action="store_true",
                   help="read shards and prepare each batch as it is needed, in bounded memory, instead of "
                        "preparing every sample first (for datasets larger than memory)")
    p.add_argument("--stream-workers", type=int, default=1, metavar="N",
                   help="with --stream: processes preparing the next batches (default: 1; 0: none)")
    p.add_argument("--debug", action="store_true", help="train 3 steps only (smoke test)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from perception.train import train
    from sim.lifetime import keep_freed_heap

    keep_freed_heap()  # a training step reuses warm heap instead of faulting in fresh pages

    spec = get_category(args.category)
    for folder in args.data:
        data_category = read_manifest(folder)["config"]["category"]
        if data_category != args.category:
            raise ValueError(f"--data {folder} holds {data_category!r} samples, not {args.category!r}")
    if args.init_new_bins and args.init_from is None:
        raise ValueError("--init-new-bins needs --init-from.")
    base = TrainConfig(
        data_dir=str(args.data[0]), extra_data_dirs=[str(d) for d in args.data[1:]], out=str(args.out),
        model=args.model, minutes=args.minutes, init_new_bins=args.init_new_bins,
        max_steps=args.max_steps, batch_size=args.batch_size, seed=args.seed, device=args.device,
        num_threads=args.threads, debug=args.debug, progress=not args.no_progress,
        init_from=str(args.init_from or ""), stream=args.stream, stream_workers=args.stream_workers,
    ).to_dict()
    if args.init_from is not None:
        from perception.checkpoint import load

        src = load(args.init_from, category=args.category)
        if src.model_type != args.model:
            raise ValueError(f"--init-from {args.init_from} is a {src.model_type} checkpoint, not {args.model}")
        base[args.model] = src.config.to_dict()
    for model in ("flow6d", "regression"):
        base[model]["category"] = args.category
        base[model]["num_parts"] = spec.num_parts
        if "num_joints" in base[model]:
            base[model]["num_joints"] = spec.num_joints
        if "encoder" in base[model]:
            base[model]["encoder"]["num_points"] = spec.num_points
    config = TrainConfig.from_dict(apply_overrides(base, args.set))
    result = train(config)
    print(f"trained {result.steps} steps in {result.elapsed_s:.0f} s ({result.s_per_step:.2f} s/step); "
          f"checkpoint: {result.checkpoint}")
    return 0
