"""How much an evaluation's figures move with the sampler's seed alone.

    python -m tools.seed_spread runs/seeds/scissors.s0.eval.json runs/seeds/scissors.s1.eval.json ...

Each file is one `flow6d evaluate ... --seed S --json FILE` report of the same checkpoint on the
same test set (`scripts/evaluate_seeds.sh` writes them). The seed picks each cloud's resamplings
and the samplers' draws (and, with `--perturb`, the perturbation), so one estimate's gross miss
can come and go with it; a per-part mean made mostly of a few such misses moves with it too.
Prints one markdown row per report and a row of the mean, min and max over them: 5deg2cm and
10deg5cm of the root part, every part's mean rotation error, every joint's mean state error.
"""
from __future__ import annotations

import argparse
import json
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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("reports", nargs="+", type=Path, help="flow6d evaluate --json files, one per seed")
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
        print("\n".join(spread_table(loaded)))
    except KeyError as e:
        raise SystemExit(f"seed_spread: a report has no {e} field: is it a flow6d evaluate --json file?")
    except ValueError as e:
        raise SystemExit(f"seed_spread: {e}")


if __name__ == "__main__":
    main()
