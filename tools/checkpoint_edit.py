"""Edit a checkpoint's inference settings in place.

    python -m tools.checkpoint_edit set-hypotheses N CKPT [CKPT ...]
    python -m tools.checkpoint_edit set-tracking-prior-dims {rotation,pose} CKPT [CKPT ...]

Both are inference settings: the weights, bins and training stats stay as they are.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from perception.checkpoint import set_hypotheses, set_tracking_prior_dims
from perception.config import PRIOR_DIM_NAMES


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tools.checkpoint_edit", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("set-hypotheses", help="default pooled hypotheses per cloud (flow6d evaluate --hypotheses)")
    p.add_argument("num", type=int)
    p.add_argument("checkpoints", nargs="+", type=Path)
    p = sub.add_parser("set-tracking-prior-dims",
                       help="where tracked views take their prior's bins (perception.tracking, the anchor mode)")
    p.add_argument("dims", choices=PRIOR_DIM_NAMES)
    p.add_argument("checkpoints", nargs="+", type=Path)
    args = ap.parse_args(argv)
    try:
        for path in args.checkpoints:
            if args.command == "set-hypotheses":
                set_hypotheses(path, args.num)
                print(f"{path}: hypotheses.num = {args.num}")
            else:
                set_tracking_prior_dims(path, args.dims)
                print(f"{path}: tracking_prior_dims = {args.dims}")
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"checkpoint: {e}") from None


if __name__ == "__main__":
    main()
