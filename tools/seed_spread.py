"""How much an evaluation's figures move with the sampler's seed alone.

    python -m tools.seed_spread runs/seeds/scissors.s0.eval.json runs/seeds/scissors.s1.eval.json ...
    python -m tools.seed_spread --across runs/seeds/hard/{bottle,bowl,box,can,mug}.s*.eval.json

Each file is one `flow6d evaluate ... --seed S --json FILE` report of the same checkpoint on the
same test set (`scripts/evaluate_seeds.sh` writes them). The seed picks each cloud's resamplings
and the samplers' draws (and, with `--perturb`, the perturbation), so one estimate's gross miss
can come and go with it; a per-part mean made mostly of a few such misses moves with it too.
Prints one markdown row per report and a row of the mean, min and max over them: 5deg2cm and
10deg5cm of the root part, every part's mean rotation error, every joint's mean state error.

`--across`: reports of several categories (the seed read from each file name's `.sSEED.`), one
row per seed with the mean over the categories of 5deg2cm and 10deg5cm, and of the toppled
objects' where every report has them (the hard-world issue's rigid means), then their mean,
min and max.
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any


def figures(report: dict[str, Any]) -> dict[str, float]:
    """One report -> its named figures, in a fixed order."""
    out = {"5deg2cm": float(report["metrics"]["acc_5deg2cm"]), "10deg5cm": float(report["metrics"]["acc_10deg5cm"])}
    for part in report.get("parts", []):
        out[f"{part['name']} rot (deg)"] = float(part["rot_err_deg_mean"])
    for joint in report.get("joints", []):
        out[f"{joint['name']} state ({joint['state_unit']})"] = float(joint["state_err_mean"])
    return out


def spread_table(reports: list[tuple[str, dict[str, Any]]]) -> list[str]:
    """(label, report) pairs -> markdown lines: one row per report, then mean and [min, max]."""
    if not reports:
        raise ValueError("no reports given.")
    rows = [(label, figures(r)) for label, r in reports]
    keys = list(rows[0][1])
    for label, f in rows[1:]:
        if list(f) != keys:
            raise ValueError(f"{label} reports other figures ({', '.join(f)}) than {rows[0][0]} ({', '.join(keys)}).")
    digits = {k: 3 if "state" in k else (1 if "deg2cm" in k or "deg5cm" in k else 2) for k in keys}
    lines = ["| report | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for label, f in rows:
        lines.append(f"| {label} | " + " | ".join(f"{f[k]:.{digits[k]}f}" for k in keys) + " |")
    cells = []
    for k in keys:
        v = [f[k] for _, f in rows]
        cells.append(f"{sum(v) / len(v):.{digits[k]}f} [{min(v):.{digits[k]}f}, {max(v):.{digits[k]}f}]")
    lines.append(f"| mean [min, max] of {len(rows)} | " + " | ".join(cells) + " |")
    return lines


def across_figures(report: dict[str, Any]) -> dict[str, float]:
    """One category's report -> the figures its rigid mean is made of."""
    out = {k: v for k, v in figures(report).items() if k in ("5deg2cm", "10deg5cm")}
    toppled = report.get("by_rest_pose", {}).get("toppled")
    if toppled:
        out["toppled 5deg2cm"] = float(toppled["acc_5deg2cm"])
        out["toppled 10deg5cm"] = float(toppled["acc_10deg5cm"])
    return out


def seed_of(label: str) -> int:
    """The seed in a file name written by scripts/evaluate_seeds.sh (NAME.sSEED.eval.json)."""
    m = re.search(r"\.s(\d+)\.", label)
    if m is None:
        raise ValueError(f"{label}: no .sSEED. in the name (scripts/evaluate_seeds.sh writes NAME.sSEED.eval.json).")
    return int(m.group(1))


def across_table(reports: list[tuple[str, dict[str, Any]]]) -> list[str]:
    """(file name, report) pairs of several categories and seeds -> markdown lines: per seed the
    mean over the categories, then the mean and [min, max] over the seeds."""
    if not reports:
        raise ValueError("no reports given.")
    by_seed: dict[int, dict[str, dict[str, float]]] = {}
    for label, r in reports:
        seed = seed_of(label)
        cats = by_seed.setdefault(seed, {})
        if r["category"] in cats:
            raise ValueError(f"{label}: a second {r['category']} report for seed {seed}.")
        cats[r["category"]] = across_figures(r)
    seeds = sorted(by_seed)
    names = sorted(by_seed[seeds[0]])
    for seed in seeds:
        if sorted(by_seed[seed]) != names:
            raise ValueError(f"seed {seed} has reports of {', '.join(sorted(by_seed[seed]))}, seed {seeds[0]} of {', '.join(names)}.")
    keys = [k for k in across_figures(reports[0][1]) if all(k in f for c in by_seed.values() for f in c.values())]
    means = {seed: {k: sum(by_seed[seed][c][k] for c in names) / len(names) for k in keys} for seed in seeds}
    lines = [f"mean over {', '.join(names)}", "| seed | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for seed in seeds:
        lines.append(f"| {seed} | " + " | ".join(f"{means[seed][k]:.1f}" for k in keys) + " |")
    cells = []
    for k in keys:
        v = [means[seed][k] for seed in seeds]
        cells.append(f"{sum(v) / len(v):.1f} [{min(v):.1f}, {max(v):.1f}]")
    lines.append(f"| mean [min, max] of {len(seeds)} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("reports", nargs="+", type=Path, help="flow6d evaluate --json files, one per seed")
    ap.add_argument("--across", action="store_true", help="several categories: the mean over them, seed by seed")
    args = ap.parse_args(argv)
    loaded = []
    for path in args.reports:
        if not path.is_file():
            raise SystemExit(f"seed_spread: no report at {path}.")
        try:
            loaded.append((path.name, json.loads(path.read_text())))
        except json.JSONDecodeError as e:
            raise SystemExit(f"seed_spread: {path} is not a JSON report ({e.msg}).")
    try:
        print("\n".join(across_table(loaded) if args.across else spread_table(loaded)))
    except KeyError as e:
        raise SystemExit(f"seed_spread: a report has no {e} field: is it a flow6d evaluate --json file?")
    except ValueError as e:
        raise SystemExit(f"seed_spread: {e}")


if __name__ == "__main__":
    main()
