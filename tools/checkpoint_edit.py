"""Edit a checkpoint's inference settings in place.

    python -m tools.checkpoint_edit set-hypotheses N CKPT [CKPT ...]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from perception.checkpoint import set_hypotheses


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tools.checkpoint_edit", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("set-hypotheses", help="default pooled hypotheses per cloud (flow6d evaluate --hypotheses)")
    p.add_argument("num", type=int)
    p.add_argument("checkpoints", nargs="+", type=Path)
    args = ap.parse_args(argv)
    try:
        for path in args.checkpoints:
            set_hypotheses(path, args.num)
            print(f"{path}: hypotheses.num = {args.num}")
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"checkpoint: {e}") from None


if __name__ == "__main__":
    main()
