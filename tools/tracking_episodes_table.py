"""Episodes from scratch against episodes with tracking: the table of a `scripts/tracking_episodes.sh` run.

    python -m tools.tracking_episodes_table runs/tracking-episodes

OUT_DIR holds the benchmark logs `cold.jsonl` and `tracked.jsonl` (and `cold-disturb.jsonl`,
`tracked-disturb.jsonl`, the same with `--disturb`). Prints, per category, the successes of
each mode on the same trials, the trials whose outcome differs (index and each mode's reason),
how many of those the second mode gained and lost with the exact sign test's p-value (how likely
so uneven a split is if both modes succeed equally often), the estimator's mean wall ms per
observation and the fraction of observations that were tracked rather than cold-started.

    python -m tools.tracking_episodes_table --pair runs/a/tracked.jsonl runs/b/tracked.jsonl

compares any two benchmark logs of the same seeded trials the same way (e.g. two settings of
tracking), the first in the place of `cold`; `--pair` repeats, for several sets at once. A last
line sums every set shown: both modes' successes, gained / lost and the sign test over them.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from grasping.benchmark import paired_sign_test


def read_trials(path: Path) -> dict[tuple[str, int], dict]:
    """A benchmark log -> {(category, index): line}; the last line of a trial wins (a resumed log)."""
    trials = {}
    for text in path.read_text().splitlines():
        if text.strip():
            line = json.loads(text)
            trials[(line["category"], int(line["index"]))] = line
    return trials


def mode_figures(lines: list[dict]) -> dict[str, float]:
    """Successes, trials, ms per observation and the tracked fraction of a category's trials."""
    observations = sum(line["info"].get("observations", 0.0) for line in lines)
    estimate_s = sum(line["timings"].get("estimate", 0.0) for line in lines)
    tracked = sum(line["info"].get("tracked_views", 0.0) for line in lines)
    return {"successes": sum(bool(line["success"]) for line in lines), "trials": len(lines),
            "ms_per_observation": 1e3 * estimate_s / observations if observations else float("nan"),
            "tracked_fraction": tracked / observations if observations else float("nan")}


def compare(cold: dict[tuple[str, int], dict], tracked: dict[tuple[str, int], dict]) -> list[dict]:
    """Per category (in log order), both modes' figures on the trials both logs hold."""
    shared = [key for key in cold if key in tracked]
    rows = []
    for category in dict.fromkeys(c for c, _ in shared):
        keys = [k for k in shared if k[0] == category]
        differ = [(i, cold[(c, i)]["reason"], tracked[(c, i)]["reason"]) for c, i in keys
                  if cold[(c, i)]["success"] != tracked[(c, i)]["success"]]
        gained = sum(bool(tracked[(c, i)]["success"]) for c, i in keys if not cold[(c, i)]["success"])
        rows.append({"category": category, "cold": mode_figures([cold[k] for k in keys]),
                     "tracked": mode_figures([tracked[k] for k in keys]), "differ": differ,
                     "gained": gained, "lost": len(differ) - gained,
                     "p": paired_sign_test(gained, len(differ) - gained)})
    return rows


def table(rows: list[dict], title: str, names: tuple[str, str] = ("cold", "tracked")) -> list[str]:
    a, b = names
    lines = ["", title, f"| category | successes: {a} / {b} (of) | outcomes that differ: index {a} -> {b} "
             f"| gained / lost, p | ms per observation: {a} / {b} | views tracked: {a} / {b} |", "|---|---|---|---|---|---|"]
    for r in rows:
        c, t = r["cold"], r["tracked"]
        differ = ", ".join(f"{i} {x} -> {y}" for i, x, y in r["differ"]) or "none"
        lines.append(f"| {r['category']} | {c['successes']} / {t['successes']} ({c['trials']}) | {differ} "
                     f"| {r['gained']} / {r['lost']}, {r['p']:.2f} "
                     f"| {c['ms_per_observation']:.1f} / {t['ms_per_observation']:.1f} "
                     f"| {c['tracked_fraction']:.2f} / {t['tracked_fraction']:.2f} |")
    return lines


def total(rows: list[dict]) -> str:
    """One line over every set of `rows`: both modes' successes, and gained / lost with the sign test."""
    gained, lost = sum(r["gained"] for r in rows), sum(r["lost"] for r in rows)
    first, second = (sum(r[m]["successes"] for r in rows) for m in ("cold", "tracked"))
    trials = sum(r["cold"]["trials"] for r in rows)
    sets = f"the {len(rows)} sets" if len(rows) != 1 else "the set"
    return (f"over {sets} above: {first} / {second} successes of {trials} trials, "
            f"gained / lost {gained} / {lost}, p = {paired_sign_test(gained, lost):.2f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out_dir", type=Path, nargs="?", help="the folder scripts/tracking_episodes.sh wrote")
    p.add_argument("--pair", type=Path, nargs=2, action="append", metavar=("FIRST", "SECOND"),
                   help="compare these two logs instead (repeat for more sets; a total line follows)")
    args = p.parse_args(argv)
    if (args.out_dir is None) == (args.pair is None):
        p.error("give either OUT_DIR or --pair FIRST SECOND")
    if args.pair is not None:
        for path in (path for pair in args.pair for path in pair):
            if not path.is_file():
                p.error(f"no benchmark log at {path}")
        sets = [(first, second, f"{first} against {second}", ("first", "second")) for first, second in args.pair]
    else:
        sets = [(args.out_dir / f"cold{suffix}.jsonl", args.out_dir / f"tracked{suffix}.jsonl", title, ("cold", "tracked"))
                for suffix, title in (("", "Episodes"), ("-disturb", "Episodes with the object pushed (--disturb)"))]
        sets = [entry for entry in sets if entry[0].is_file() and entry[1].is_file()]
        if not sets:
            p.error(f"no cold.jsonl and tracked.jsonl pair in {args.out_dir}")
    lines: list[str] = []
    rows: list[dict] = []
    for first, second, title, names in sets:
        set_rows = compare(read_trials(first), read_trials(second))
        rows += set_rows
        lines += table(set_rows, title, names)
    print("\n".join(lines + ["", total(rows)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
