"""`tools.steps_table` puts each step pair's seed means beside the baseline pair's."""
from __future__ import annotations

import json

import pytest

from tools.steps_table import main, table


def _write(root, pair, split, category, seed, acc, rot):
    folder = root / pair / split
    folder.mkdir(parents=True, exist_ok=True)
    report = {"category": category, "metrics": {"acc_5deg2cm": acc, "acc_10deg5cm": acc + 5.0},
              "parts": [{"name": "body", "rot_err_deg_mean": rot}], "joints": []}
    (folder / f"{category}.s{seed}.eval.json").write_text(json.dumps(report))


def test_means_over_seeds_and_changes_from_the_baseline(tmp_path):
    for seed, (acc, rot) in enumerate(((80.0, 2.0), (82.0, 4.0))):
        _write(tmp_path, "10_10", "hard", "mug", seed, acc, rot)
        _write(tmp_path, "3_2", "hard", "mug", seed, acc - 1.0, rot + 0.5)
    _write(tmp_path, "10_10", "hard", "can", 0, 90.0, 1.0)  # no other pair: left out
    _write(tmp_path, "10_10", "hard", "box", 0, 70.0, 9.0)
    _write(tmp_path, "5_5", "hard", "box", 0, 71.0, 9.0)  # only 5_5 beside the baseline
    lines = table(tmp_path, "10_10")
    assert "hard, mug, seeds 0, 1: mean (change from 10_10)" in lines
    assert not any("can" in line for line in lines)
    assert "| 10, 10 | 81.0 | 86.0 | 3.00 |" in lines
    assert "| 3, 2 | 80.0 (-1.0) | 85.0 (-1.0) | 3.50 (+0.50) |" in lines
    box = lines.index("hard, box, seeds 0: mean (change from 10_10)")
    assert lines[box + 3:box + 5] == ["| 10, 10 | 70.0 | 75.0 | 9.00 |", "| 5, 5 | 71.0 (+1.0) | 76.0 (+1.0) | 9.00 (+0.00) |"]
    # Pairs sort by DFM then CFM steps, most first: the baseline row leads.
    assert lines.index("| 10, 10 | 81.0 | 86.0 | 3.00 |") < lines.index("| 3, 2 | 80.0 (-1.0) | 85.0 (-1.0) | 3.50 (+0.50) |")


def test_a_missing_baseline_or_folder_is_one_line(tmp_path, capsys):
    _write(tmp_path, "3_2", "single", "mug", 0, 99.0, 1.0)
    with pytest.raises(ValueError, match="no 10_10 folder"):
        table(tmp_path, "10_10")
    with pytest.raises(SystemExit, match="no folder at"):
        main([str(tmp_path / "absent")])
