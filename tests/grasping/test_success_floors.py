"""Closed-loop success with the shipped checkpoints stays at its floor (tools.grasp_floors)."""
import json

import pytest

from tools.grasp_floors import (CI_CASES, DECLUTTER_CASES, FLOORS_FILE, case_name, declutter_case_name, run_case,
                             run_declutter_case)


def test_every_ci_case_has_a_floor():
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    names = [case_name(*c) for c in CI_CASES] + [declutter_case_name(e) for e in DECLUTTER_CASES]
    missing = [n for n in names if n not in floors]
    assert not missing, f"run `python -m tools.grasp_floors measure` for {missing}"
    vacuous = [n for n in names if floors[n]["floor"] < 1]
    assert not vacuous, f"a floor of 0 successes cannot fail: drop {vacuous} from CI_CASES or fix them"


@pytest.mark.slow
@pytest.mark.parametrize("category, estimator, clutter", CI_CASES, ids=[case_name(*c) for c in CI_CASES])
def test_closed_loop_success_meets_its_floor(category, estimator, clutter):
    name = case_name(category, estimator, clutter)
    floor = json.loads(FLOORS_FILE.read_text())[name]["floor"]
    result = run_case(category, estimator, clutter)
    assert result["successes"] >= floor, (f"{name}: {result['successes']}/{result['episodes']} "
                                          f"successes < floor {floor}; failures {result['failures']}")
    # Amid clutter, a success must not have knocked a neighbour off the table.
    assert result.get("neighbours_off_in_successes", 0) == 0, f"{name}: {result}"


@pytest.mark.slow
@pytest.mark.parametrize("estimator", DECLUTTER_CASES)
def test_declutter_rounds_meet_their_floor(estimator):
    name = declutter_case_name(estimator)
    floor = json.loads(FLOORS_FILE.read_text())[name]["floor"]
    result = run_declutter_case(estimator)
    assert result["successes"] >= floor, f"{name}: {result} < floor {floor}"
