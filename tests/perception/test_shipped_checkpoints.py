"""Every shipped checkpoint still meets its accuracy floor on the freshly generated CI test set."""
import json

import pytest

from perception.shipped import ACCURACIES, ERRORS, FLOORS_FILE, category_of, ci_dataset, measure, shipped_checkpoints

CHECKPOINTS = shipped_checkpoints()


def test_every_shipped_checkpoint_has_a_floor():
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    missing = [c.name for c in CHECKPOINTS if c.name not in floors]
    assert not missing, f"run `python -m perception.shipped measure` for {missing}"


@pytest.fixture(scope="module")
def ci_root(tmp_path_factory):
    return tmp_path_factory.mktemp("ci")  # one CI test set per category, shared by its checkpoints


@pytest.mark.slow
@pytest.mark.parametrize("checkpoint", CHECKPOINTS, ids=[c.name for c in CHECKPOINTS])
def test_shipped_checkpoint_meets_its_floor(checkpoint, ci_root):
    floor = json.loads(FLOORS_FILE.read_text())[checkpoint.name]["floor"]
    data = ci_dataset(category_of(checkpoint), ci_root)
    metrics = measure(checkpoint, data)["metrics"]
    for key in ACCURACIES:
        assert metrics[key] >= floor[key], f"{checkpoint.name}: {key} {metrics[key]:.1f} < floor {floor[key]}"
    for key in ERRORS:
        assert metrics[key] <= floor[key], f"{checkpoint.name}: {key} {metrics[key]:.2f} > floor {floor[key]}"
