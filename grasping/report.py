"""README table from benchmark JSONs: estimators side by side per category (no hand copying).

    python -m grasping.report runs/bench50-flow6d.json runs/bench50-regression.json runs/bench50-oracle.json

One row per category (in the order of the first file), one column group per file's estimator:
successes / episodes, rate, Wilson 95 % interval and failures by reason; then the pick and open
means of each estimator over the categories it ran.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _cell(entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "- | - |"
    lo, hi = entry["ci95"]
    fails = ", ".join(f"{k} {v}" for k, v in sorted(entry["failures"].items())) or "-"
    return f"{entry['successes']}/{entry['episodes']} ({entry['success_rate']:.0f} %, {lo:.0f} to {hi:.0f}) | {fails} |"


def table(summaries: list[dict[str, Any]]) -> str:
    """Markdown: category, task, then (successes, failures) per estimator; means at the bottom."""
    names = [s["estimator"] for s in summaries]
    head = "| category | task | " + " | ".join(f"{n}: successes (rate, Wilson 95 %) | {n}: failures" for n in names) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(names))]
    categories: list[str] = []
    for s in summaries:
        categories += [c for c in s["per_category"] if c not in categories]
    for c in categories:
        task = next(s["per_category"][c]["task"] for s in summaries if c in s["per_category"])
        lines.append(f"| {c} | {task} | " + " ".join(_cell(s["per_category"].get(c)) for s in summaries))
    for task in ("pick", "open"):
        cells = []
        for s in summaries:
            rates = [e["success_rate"] for e in s["per_category"].values() if e["task"] == task]
            cells.append(f"{sum(rates) / len(rates):.1f} % over {len(rates)} | |" if rates else "- | |")
        lines.append(f"| **{task} mean** | | " + " ".join(cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("summaries", nargs="+", type=Path, help="benchmark JSON files (flow6d benchmark --json)")
    args = ap.parse_args(argv)
    missing = [str(p) for p in args.summaries if not p.is_file()]
    if missing:
        raise SystemExit(f"report: no benchmark JSON at {', '.join(missing)}")
    print(table([json.loads(p.read_text()) for p in args.summaries]))


if __name__ == "__main__":
    main()
