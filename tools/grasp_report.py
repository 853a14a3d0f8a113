"""README table from benchmark JSONs: estimators side by side per category (no hand copying).

    python -m tools.grasp_report runs/bench50-flow6d.json runs/bench50-regression.json runs/bench50-oracle.json

One row per category (in the order of the first file), one column group per file's estimator:
successes / episodes, rate, Wilson 95 % interval and failures by reason; then the pick and open
means of each estimator over the categories it ran. `--update FILE` (repeatable) replaces the
categories FILE ran in the same estimator's column (a rerun of some categories after a change
that only they exercise); those cells are marked with a dagger.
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
    mark = " †" if entry.get("updated") else ""
    return f"{entry['successes']}/{entry['episodes']}{mark} ({entry['success_rate']:.0f} %, {lo:.0f} to {hi:.0f}) | {fails} |"


def apply_updates(summaries: list[dict[str, Any]], updates: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each update's categories replace those of the summary with the same estimator (marked `updated`)."""
    out = [{**s, "per_category": dict(s["per_category"])} for s in summaries]
    for u in updates:
        target = next((s for s in out if s["estimator"] == u["estimator"]), None)
        if target is None:
            raise SystemExit(f"report: --update for estimator {u['estimator']!r}, which no summary has")
        for c, entry in u["per_category"].items():
            target["per_category"][c] = {**entry, "updated": True}
    return out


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
    ap.add_argument("--update", action="append", type=Path, default=[],
                    help="a benchmark JSON whose categories replace the same estimator's (repeatable)")
    args = ap.parse_args(argv)
    missing = [str(p) for p in args.summaries + args.update if not p.is_file()]
    if missing:
        raise SystemExit(f"report: no benchmark JSON at {', '.join(missing)}")
    summaries = apply_updates([json.loads(p.read_text()) for p in args.summaries],
                              [json.loads(p.read_text()) for p in args.update])
    print(table(summaries))


if __name__ == "__main__":
    main()
