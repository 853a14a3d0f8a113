"""Closed-loop success floors of the shipped checkpoints, checked in CI.

    python -m grasping.floors measure [--cases can:flow6d,laptop:flow6d]

Runs `CI_EPISODES` seeded episodes (benchmark seed `CI_SEED`) per (category, estimator) case and
writes `assets/checkpoints/grasp_floors.json`: the measured successes and a floor one success
under them. `tests/grasping/test_success_floors.py` reruns the same episodes (deterministic for
a seed) and fails below a floor, so a change that breaks grasping cannot land.
"""
from __future__ import annotations

import argparse
import json
from typing import Any

from assets import CHECKPOINT_DIR
from grasping.benchmark import benchmark

FLOORS_FILE = CHECKPOINT_DIR / "grasp_floors.json"
CI_SEED = 1000
CI_EPISODES = 4
# A handful of categories: rigid picks, a pick around child parts, and the three open tasks.
CI_CASES: tuple[tuple[str, str], ...] = (("can", "flow6d"), ("mug", "flow6d"), ("box", "flow6d"),
                                         ("scissors", "flow6d"), ("laptop", "flow6d"), ("drawer", "flow6d"),
                                         ("dishwasher", "flow6d"))


def case_name(category: str, estimator: str) -> str:
    return f"{category}:{estimator}"


def run_case(category: str, estimator: str) -> dict[str, Any]:
    """The CI episodes of one case: {"successes", "episodes", "failures"}."""
    s = benchmark([category], CI_EPISODES, CI_SEED, estimator=estimator)["per_category"][category]
    return {"successes": s["successes"], "episodes": s["episodes"], "failures": s["failures"]}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("measure",))
    ap.add_argument("--cases", default="", help="comma-separated category:estimator subset (default: all CI cases)")
    args = ap.parse_args(argv)
    wanted = set(filter(None, args.cases.split(",")))
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    for category, estimator in CI_CASES:
        name = case_name(category, estimator)
        if wanted and name not in wanted:
            continue
        result = run_case(category, estimator)
        floors[name] = {**result, "floor": max(0, result["successes"] - 1), "ci_seed": CI_SEED}
        print(name, json.dumps(floors[name]), flush=True)
    FLOORS_FILE.write_text(json.dumps(floors, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
