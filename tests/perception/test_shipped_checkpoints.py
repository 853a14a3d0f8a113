"""Every shipped checkpoint still meets its accuracy floor on the freshly generated CI test set."""
import copy
import json

import pytest

from tools.pose_floors import (CI_MIN_VISIB, FLOORS_FILE, category_of, ci_dataset, floors_from, floors_of, measure,
                                shipped_checkpoints, violations)

CHECKPOINTS = shipped_checkpoints()


def test_every_shipped_checkpoint_has_a_floor():
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    missing = [c.name for c in CHECKPOINTS if c.name not in floors]
    assert not missing, f"run `python -m tools.pose_floors measure` for {missing}"


@pytest.fixture(scope="module")
def ci_root(tmp_path_factory):
    return tmp_path_factory.mktemp("ci")  # one CI test set per category, shared by its checkpoints


def _hard_floored() -> list:
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    return [c for c in CHECKPOINTS if floors_of(floors.get(c.name, {"floor": {}}), "hard")]


HARD = _hard_floored()


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint", CHECKPOINTS, ids=[c.name for c in CHECKPOINTS])
def test_shipped_checkpoint_meets_its_floor(checkpoint, ci_root):
    floor = json.loads(FLOORS_FILE.read_text())[checkpoint.name]["floor"]
    data = ci_dataset(category_of(checkpoint), ci_root)
    missed = violations(measure(checkpoint, data), floor)
    assert not missed, f"{checkpoint.name}: " + "; ".join(missed)


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint", HARD, ids=[c.name for c in HARD])
def test_shipped_checkpoint_meets_its_hard_world_floor(checkpoint, ci_root):
    floor = floors_of(json.loads(FLOORS_FILE.read_text())[checkpoint.name], "hard")
    data = ci_dataset(category_of(checkpoint), ci_root, scene="hard")
    missed = violations(measure(checkpoint, data, min_visib=CI_MIN_VISIB), floor)
    assert not missed, f"{checkpoint.name} (hard world): " + "; ".join(missed)


def test_hard_floors_are_optional_and_kept_apart():
    entry = {"floor": {"acc_5deg2cm": 95.0}}
    assert floors_of(entry, "single") == {"acc_5deg2cm": 95.0} and floors_of(entry, "hard") is None
    entry["hard"] = {"floor": {"acc_5deg2cm": 60.0}}
    assert floors_of(entry, "hard") == {"acc_5deg2cm": 60.0}
    with pytest.raises(ValueError, match="scene must be one of"):
        ci_dataset("mug", ".", scene="cluttered")


def test_floors_track_child_parts_and_joints_and_catch_a_regression():
    report = {"metrics": {"acc_10deg5cm": 90.0, "acc_5deg2cm": 60.0, "rot_err_deg_median": 3.0, "trans_err_cm_mean": 1.0},
              "parts": [{"name": "base", "rot_err_deg_mean": 4.0, "trans_err_norm_mean": 0.05},
                        {"name": "lid", "rot_err_deg_mean": 5.0, "trans_err_norm_mean": 0.06}],
              "joints": [{"name": "lid_hinge", "state_err_mean": 0.1, "state_unit": "rad"}]}
    floors = floors_from(report, margin=5)
    assert floors["acc_5deg2cm"] == 55.0 and floors["parts.lid.rot_err_deg_mean"] == 5.75
    assert "parts.base.rot_err_deg_mean" not in floors  # the root is the top-level metrics
    assert floors["joints.lid_hinge.state_err_mean"] == pytest.approx(0.125)
    assert violations(report, floors) == []
    worse = copy.deepcopy(report)
    worse["metrics"]["acc_5deg2cm"] = 50.0
    worse["joints"][0]["state_err_mean"] = 0.2
    assert [v.split()[0] for v in violations(worse, floors)] == ["acc_5deg2cm", "joints.lid_hinge.state_err_mean"]
