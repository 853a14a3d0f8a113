"""`tools.seed_spread` tabulates per-seed evaluation reports and their mean, min and max."""
from __future__ import annotations

import json

import pytest

from tools.seed_spread import across_table, figures, main, spread_table


def _report(acc: float, rot0: float, rot1: float, state: float) -> dict:
    return {"metrics": {"acc_5deg2cm": acc, "acc_10deg5cm": acc + 5.0},
            "parts": [{"name": "lower_blade", "rot_err_deg_mean": rot0}, {"name": "upper_blade", "rot_err_deg_mean": rot1}],
            "joints": [{"name": "pivot", "state_err_mean": state, "state_unit": "rad"}]}


def test_figures_name_every_part_and_joint_in_order():
    f = figures(_report(80.0, 9.0, 9.5, 0.07))
    assert list(f) == ["5deg2cm", "10deg5cm", "lower_blade rot (deg)", "upper_blade rot (deg)", "pivot state (rad)"]
    assert f["10deg5cm"] == 85.0 and f["upper_blade rot (deg)"] == 9.5


def test_table_rows_and_the_mean_min_max_row():
    lines = spread_table([("s0", _report(80.0, 8.0, 9.0, 0.070)), ("s1", _report(82.0, 12.0, 10.0, 0.080))])
    assert lines[2] == "| s0 | 80.0 | 85.0 | 8.00 | 9.00 | 0.070 |"
    assert lines[3] == "| s1 | 82.0 | 87.0 | 12.00 | 10.00 | 0.080 |"
    assert lines[4] == ("| mean [min, max] of 2 | 81.0 [80.0, 82.0] | 86.0 [85.0, 87.0] | 10.00 [8.00, 12.00] "
                        "| 9.50 [9.00, 10.00] | 0.075 [0.070, 0.080] |")


def test_reports_of_different_checkpoints_are_refused():
    rigid = {"metrics": {"acc_5deg2cm": 90.0, "acc_10deg5cm": 95.0}, "parts": [{"name": "body", "rot_err_deg_mean": 2.0}]}
    with pytest.raises(ValueError, match="other figures"):
        spread_table([("a", _report(80.0, 8.0, 9.0, 0.07)), ("b", rigid)])


def test_cli_prints_the_table_and_names_a_bad_file(tmp_path, capsys):
    paths = []
    for seed, rot in enumerate((8.0, 10.0)):
        p = tmp_path / f"scissors.s{seed}.eval.json"
        p.write_text(json.dumps(_report(80.0, rot, rot, 0.07)))
        paths.append(str(p))
    main(paths)
    assert "| mean [min, max] of 2 | 80.0 [80.0, 80.0] | 85.0 [85.0, 85.0] | 9.00 [8.00, 10.00]" in capsys.readouterr().out
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(SystemExit, match="broken.json is not a JSON report"):
        main([str(tmp_path / "broken.json")])
    with pytest.raises(SystemExit, match="no report at"):
        main([str(tmp_path / "missing.json")])
    (tmp_path / "other.json").write_text(json.dumps({"category": "mug"}))
    with pytest.raises(SystemExit, match="has no 'metrics' field"):
        main([str(tmp_path / "other.json")])


def _rigid(category: str, acc: float, toppled: float | None = None) -> dict:
    r = {"category": category, "metrics": {"acc_5deg2cm": acc, "acc_10deg5cm": acc + 10.0}, "parts": []}
    if toppled is not None:
        r["by_rest_pose"] = {"upright": {"acc_5deg2cm": 100.0, "acc_10deg5cm": 100.0},
                             "toppled": {"acc_5deg2cm": toppled, "acc_10deg5cm": toppled + 1.0}}
    return r


def test_across_averages_the_categories_seed_by_seed():
    reports = [("mug.s0.eval.json", _rigid("mug", 70.0, 50.0)), ("can.s0.eval.json", _rigid("can", 90.0, 70.0)),
               ("mug.s1.eval.json", _rigid("mug", 74.0, 54.0)), ("can.s1.eval.json", _rigid("can", 90.0, 70.0))]
    lines = across_table(reports)
    assert lines[0] == "mean over can, mug"
    assert lines[1] == "| seed | 5deg2cm | 10deg5cm | toppled 5deg2cm | toppled 10deg5cm |"
    assert lines[3] == "| 0 | 80.0 | 90.0 | 60.0 | 61.0 |"
    assert lines[4] == "| 1 | 82.0 | 92.0 | 62.0 | 63.0 |"
    assert lines[5] == "| mean [min, max] of 2 | 81.0 [80.0, 82.0] | 91.0 [90.0, 92.0] | 61.0 [60.0, 62.0] | 62.0 [61.0, 63.0] |"


def test_across_drops_the_toppled_columns_where_a_set_has_none_and_needs_every_category_per_seed():
    lines = across_table([("mug.s0.eval.json", _rigid("mug", 70.0, 50.0)), ("can.s0.eval.json", _rigid("can", 90.0))])
    assert lines[1] == "| seed | 5deg2cm | 10deg5cm |"
    with pytest.raises(ValueError, match="seed 1 has reports of mug, seed 0 of can, mug"):
        across_table([("mug.s0.eval.json", _rigid("mug", 70.0)), ("can.s0.eval.json", _rigid("can", 90.0)),
                      ("mug.s1.eval.json", _rigid("mug", 70.0))])
    with pytest.raises(ValueError, match="no .sSEED. in the name"):
        across_table([("mug.eval.json", _rigid("mug", 70.0))])
