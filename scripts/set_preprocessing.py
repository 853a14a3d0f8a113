"""Copy checkpoints with their input cleaning changed (no retraining: the fields act before the network).

    python scripts/set_preprocessing.py --out runs/outlier-ckpt assets/checkpoints/*.pt --set outlier_factor=4
    python scripts/set_preprocessing.py --in-place assets/checkpoints/*.pt --set outlier_factor=4

Fields: `support_margin` (metres) and `outlier_factor` (`perception.config.EncoderConfig`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flow6d_cli.evaluate import parse_preprocessing
from perception.checkpoint import set_preprocessing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--set", dest="fields", action="append", required=True, metavar="FIELD=VALUE")
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, help="folder for the copies (same file names)")
    where.add_argument("--in-place", action="store_true", help="rewrite the checkpoints themselves")
    args = ap.parse_args()
    fields = parse_preprocessing(args.fields)
    for path in args.checkpoints:
        if path.suffix != ".pt":
            continue
        out = path if args.in_place else args.out / path.name
        try:
            set_preprocessing(path, out, **fields)
        except (OSError, ValueError) as e:
            sys.exit(f"error: {e}")
        print(f"{out}: {fields}")


if __name__ == "__main__":
    main()
