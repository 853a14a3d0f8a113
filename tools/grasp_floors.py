"""Closed-loop success floors of the shipped checkpoints, checked in CI.

    python -m tools.grasp_floors measure [--cases can:flow6d,laptop:flow6d,drawer:flow6d:clutter2-4,declutter:flow6d]

Runs `CI_EPISODES` seeded episodes (benchmark seed `CI_SEED`) per (category, estimator) case and
writes `assets/checkpoints/grasp_floors.json`: the measured successes and a floor one success
under them, and the same for `CI_DECLUTTER_ROUNDS` declutter rounds (successful grasps).
`tests/grasping/test_success_floors.py` reruns the same episodes and rounds (deterministic for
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
NO_CLUTTER = (0, 0)
OPEN_CLUTTER = (2, 4)  # neighbours around an open task's object (SceneConfig.clutter)
# (category, estimator, clutter): rigid picks, a pick around child parts, the three open tasks,
# and the three open tasks amid 2 to 4 neighbours.
CI_CASES: tuple[tuple[str, str, tuple[int, int]], ...] = (
    ("can", "flow6d", NO_CLUTTER), ("mug", "flow6d", NO_CLUTTER), ("box", "flow6d", NO_CLUTTER),
    ("scissors", "flow6d", NO_CLUTTER), ("laptop", "flow6d", NO_CLUTTER), ("drawer", "flow6d", NO_CLUTTER),
    ("dishwasher", "flow6d", NO_CLUTTER),
    ("laptop", "flow6d", OPEN_CLUTTER), ("drawer", "flow6d", OPEN_CLUTTER), ("dishwasher", "flow6d", OPEN_CLUTTER))


def case_name(category: str, estimator: str, clutter: tuple[int, int] = NO_CLUTTER) -> str:
    return f"{category}:{estimator}" + (f":clutter{clutter[0]}-{clutter[1]}" if clutter[1] else "")


def run_case(category: str, estimator: str, clutter: tuple[int, int] = NO_CLUTTER) -> dict[str, Any]:
    """The CI episodes of one case: {"successes", "episodes", "failures"}, and amid clutter
    "neighbours_off_in_successes" (successes in which a neighbour left the table)."""
    config = None
    if clutter[1]:
        from grasping.episode import EpisodeConfig
        from grasping.scene import SceneConfig

        config = EpisodeConfig(scene=SceneConfig(clutter=clutter))
    s = benchmark([category], CI_EPISODES, CI_SEED, estimator=estimator, config=config)["per_category"][category]
    out = {"successes": s["successes"], "episodes": s["episodes"], "failures": s["failures"]}
    if "neighbours" in s:
        out["neighbours_off_in_successes"] = s["neighbours"]["successes_with_one_off_table"]
    return out


# Declutter (grasping.declutter): rounds of a few objects, toppled ones and mask errors included.
CI_DECLUTTER_ROUNDS = 2
CI_DECLUTTER_OBJECTS = 3
DECLUTTER_CASES: tuple[str, ...] = ("flow6d",)


def declutter_case_name(estimator: str) -> str:
    return f"declutter:{estimator}"


def run_declutter_case(estimator: str) -> dict[str, Any]:
    """The CI declutter rounds with one estimator: {"successes", "attempts", "removed", "placed", "ends"}."""
    from grasping.declutter import DeclutterConfig, declutter

    config = DeclutterConfig(objects=CI_DECLUTTER_OBJECTS)
    s = declutter(CI_DECLUTTER_ROUNDS, CI_SEED, estimator, config=config)
    return {"successes": s["successes"], "attempts": s["attempts"], "removed": s["removed"], "placed": s["placed"],
            "ends": s["ends"], "failures": s["failures"]}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("measure",))
    ap.add_argument("--cases", default="", help="comma-separated subset of case names, e.g. can:flow6d,"
                                                "drawer:flow6d:clutter2-4 (default: all CI cases)")
    args = ap.parse_args(argv)
    wanted = set(filter(None, args.cases.split(",")))
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    for case in CI_CASES:
        name = case_name(*case)
        if wanted and name not in wanted:
            continue
        result = run_case(*case)
        floors[name] = {**result, "floor": max(0, result["successes"] - 1), "ci_seed": CI_SEED}
        print(name, json.dumps(floors[name]), flush=True)
    for estimator in DECLUTTER_CASES:
        name = declutter_case_name(estimator)
        if wanted and name not in wanted:
            continue
        result = run_declutter_case(estimator)
        floors[name] = {**result, "floor": max(0, result["successes"] - 1), "ci_seed": CI_SEED,
                        "rounds": CI_DECLUTTER_ROUNDS, "objects": CI_DECLUTTER_OBJECTS}
        print(name, json.dumps(floors[name]), flush=True)
    FLOORS_FILE.write_text(json.dumps(floors, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
