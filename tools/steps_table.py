"""Accuracy against sampler steps: the four-seed means of a `scripts/sampler_steps_sweep.sh` run.

    python -m tools.steps_table runs/steps [--baseline 10_10]

OUT_DIR holds one folder per step pair (`DFM_CFM`), each with `single/` and `hard/` reports
(NAME.sSEED.eval.json). Prints, per test set and category, every step pair's mean over the
seeds of each figure `tools.seed_spread` reads (5deg2cm, 10deg5cm, every part's mean rotation
error, every joint's state error), and beside it the change from the baseline pair's mean.
A pair is shown for a category where it has reports for the baseline's seeds, a category where
some pair beside the baseline is.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from tools.seed_spread import figures, seed_of


def seed_means(folder: Path) -> dict[str, tuple[tuple[int, ...], dict[str, float]]]:
    """folder of NAME.sSEED.eval.json -> {category: (seeds, mean of each figure over them)}."""
    by_cat: dict[str, dict[int, dict[str, float]]] = {}
    for path in sorted(folder.glob("*.eval.json")):
        report = json.loads(path.read_text())
        by_cat.setdefault(report["category"], {})[seed_of(path.name)] = figures(report)
    out = {}
    for cat, seeds in by_cat.items():
        keys = list(next(iter(seeds.values())))
        out[cat] = (tuple(sorted(seeds)), {k: sum(f[k] for f in seeds.values()) / len(seeds) for k in keys})
    return out


def steps_key(name: str) -> tuple[int, int]:
    dfm, _, cfm = name.partition("_")
    return int(dfm), int(cfm)


def table(root: Path, baseline: str) -> list[str]:
    pairs = sorted((d.name for d in root.iterdir() if d.is_dir() and d.name.replace("_", "").isdigit()),
                   key=steps_key, reverse=True)
    if baseline not in pairs:
        raise ValueError(f"no {baseline} folder under {root} (pairs found: {', '.join(pairs) or 'none'}).")
    lines = []
    for split in ("single", "hard"):
        means = {p: seed_means(root / p / split) for p in pairs}
        for cat in sorted(means[baseline]):
            seeds, base = means[baseline][cat]
            others = [p for p in pairs if p != baseline and cat in means[p] and means[p][cat][0] == seeds]
            if not others:
                continue
            keys = list(base)
            lines += ["", f"{split}, {cat}, seeds {', '.join(map(str, seeds))}: mean (change from {baseline})",
                      "| DFM, CFM steps | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
            for p in [baseline, *others]:
                f = means[p][cat][1]
                digits = {k: 3 if "state" in k else (1 if "deg" in k and "cm" in k else 2) for k in keys}
                cells = [f"{f[k]:.{digits[k]}f}" + ("" if p == baseline else f" ({f[k] - base[k]:+.{digits[k]}f})")
                         for k in keys]
                lines.append(f"| {p.replace('_', ', ')} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=Path, help="the OUT_DIR of scripts/sampler_steps_sweep.sh")
    ap.add_argument("--baseline", default="10_10", help="the step pair to compare with (default: 10_10, the paper's)")
    args = ap.parse_args(argv)
    if not args.root.is_dir():
        raise SystemExit(f"steps_table: no folder at {args.root}.")
    try:
        print("\n".join(table(args.root, args.baseline)))
    except ValueError as e:
        raise SystemExit(f"steps_table: {e}")


if __name__ == "__main__":
    main()
