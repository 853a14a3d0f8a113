"""Resident memory over many benchmark episodes in one process (the benchmark's one-worker path).

    python scripts/memory_soak.py --episodes 500 --categories can,box --estimator oracle

Runs the trials exactly as `flow6d benchmark --workers 1` does (same seeds, same per-category
estimator cache) and samples this process's RSS (VmRSS, /proc) after every episode. Prints the
RSS after the warm-up, at the end, the peak, and the least-squares slope over the episodes after
the warm-up; `--json` writes every sample. A flat line is a slope of a few KiB per episode at most.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=500, help="episodes in all (default: 500)")
    parser.add_argument("--categories", default="can,box", help="comma-separated, cycled (default: can,box)")
    parser.add_argument("--estimator", default="oracle", help="estimator name (default: oracle)")
    parser.add_argument("--seed", type=int, default=0, help="benchmark seed (default: 0)")
    parser.add_argument("--warmup", type=int, default=10, help="episodes before the slope is fitted (default: 10)")
    parser.add_argument("--json", type=Path, default=None, help="write every sample here")
    parser.add_argument("--trim", action="store_true", help="malloc_trim(0) after every episode (glibc)")
    parser.add_argument("--tracemalloc", action="store_true", help="print the Python allocation sites that grew")
    args = parser.parse_args()
    trim = None
    if args.trim:
        import ctypes

        trim = ctypes.CDLL("libc.so.6").malloc_trim
    if args.tracemalloc:
        import tracemalloc

        tracemalloc.start(8)
    baseline = None

    from grasping.benchmark import _init, parse_categories, run_trial, trials

    categories = parse_categories(args.categories)
    per = -(-args.episodes // len(categories))
    todo = [t for i in range(per) for t in trials(categories, per, args.seed)[i::per]][: args.episodes]
    from grasping.episode import EpisodeConfig

    # Every view from scratch, as the figures of docs/faults.md were measured.
    _init(args.estimator, None, None, False, EpisodeConfig(tracking=False))
    samples, t0 = [], time.perf_counter()
    start = rss_mib()
    for n, trial in enumerate(todo, 1):
        line = run_trial(trial)
        if trim is not None:
            trim(0)
        if args.tracemalloc and n == args.warmup:
            baseline = tracemalloc.take_snapshot()
        samples.append({"episode": n, "category": trial.category, "rss_mib": rss_mib(), "success": line["success"]})
    rss = np.array([s["rss_mib"] for s in samples])
    after = rss[min(args.warmup, len(rss) - 1):]
    slope = float(np.polyfit(np.arange(len(after)), after, 1)[0]) if len(after) > 1 else float("nan")
    summary = {"episodes": len(samples), "seconds": round(time.perf_counter() - t0, 1), "rss_start_mib": round(start, 1),
               "rss_after_warmup_mib": round(float(after[0]), 1), "rss_end_mib": round(float(rss[-1]), 1),
               "rss_peak_mib": round(float(rss.max()), 1), "slope_kib_per_episode": round(slope * 1024, 2),
               "successes": int(sum(s["success"] for s in samples))}
    print(json.dumps(summary))
    if baseline is not None:
        for stat in tracemalloc.take_snapshot().compare_to(baseline, "traceback")[:8]:
            print(f"{stat.size_diff / 1024:+9.1f} KiB in {stat.count_diff:+d} blocks at")
            print("    " + "\n    ".join(stat.traceback.format()[-4:]))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": summary, "samples": samples}, indent=1) + "\n")


if __name__ == "__main__":
    main()
