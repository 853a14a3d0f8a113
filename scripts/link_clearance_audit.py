"""Which episodes the links' hull test against the table (`PlannerConfig.link_clearance`) decides.

    python scripts/link_clearance_audit.py AUDIT.jsonl -- BENCHMARK_ARGS...

Runs `flow6d benchmark BENCHMARK_ARGS` in this process (pass `--workers 1`) with
`grasping.feasibility.path_clear` wrapped: every call also computes the verdict without the
hull test (the centre lines and the hand only), and each episode in which the two verdicts ever
differ gets a line in AUDIT.jsonl (category, seed, how many calls differed). Every other
episode made each decision as it would without the hull test, so its outcome is the one the
planner without it gives, draw for draw.
"""
from __future__ import annotations

import dataclasses
import json
import sys

import grasping.benchmark as benchmark
import grasping.feasibility as feasibility
from flow6d_cli.main import main as flow6d_main

_with_hulls = feasibility.path_clear
_counts: dict[str, int] = {"calls": 0, "differ": 0}


def _audited_path_clear(kin, path, config, wrist_floor=None):
    verdict = _with_hulls(kin, path, config, wrist_floor)
    without = _with_hulls(kin, path, dataclasses.replace(config, link_clearance=-1e9, link_floor=-1e9), wrist_floor)
    _counts["calls"] += 1
    _counts["differ"] += int(verdict != without)
    return verdict


def main() -> int:
    if len(sys.argv) < 3 or sys.argv[2] != "--":
        print("usage: python scripts/link_clearance_audit.py AUDIT.jsonl -- BENCHMARK_ARGS...", file=sys.stderr)
        return 2
    audit_path, bench_args = sys.argv[1], sys.argv[3:]
    workers = bench_args[bench_args.index("--workers") + 1] if "--workers" in bench_args[:-1] else "1"
    if workers != "1" or "--ray" in bench_args:
        print("link_clearance_audit: the audit wraps the planner in this process; pass --workers 1 (no --ray).", file=sys.stderr)
        return 2
    run_trial = benchmark.run_trial

    def audited_trial(trial):
        _counts.update(calls=0, differ=0)
        line = run_trial(trial)
        if _counts["differ"]:
            with open(audit_path, "a") as f:
                f.write(json.dumps({"category": trial.category, "seed": trial.seed, "differing_calls": _counts["differ"],
                                    "calls": _counts["calls"], "success": line.get("success"),
                                    "reason": line.get("reason")}) + "\n")
        return line

    feasibility.path_clear = _audited_path_clear
    benchmark.run_trial = audited_trial
    return flow6d_main(["benchmark", *bench_args])


if __name__ == "__main__":
    sys.exit(main())
