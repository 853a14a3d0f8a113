import json

import pytest

from tools import tracking_episodes_table as tet


def _write(path, lines):
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))


def _line(category, index, success, reason="success", estimate_s=0.1, observations=5, tracked=None):
    info = {"observations": observations}
    if tracked is not None:
        info["tracked_views"] = tracked
    return {"category": category, "index": index, "success": success, "reason": reason,
            "timings": {"estimate": estimate_s}, "info": info}


def test_compares_the_trials_both_logs_hold(tmp_path, capsys):
    _write(tmp_path / "cold.jsonl", [_line("mug", 0, True), _line("mug", 1, False, "no_grasp"),
                                     _line("mug", 2, True), _line("box", 0, True, estimate_s=0.2, observations=4)])
    # Trial 2 is missing from the tracked log (still running); trial 1's last line wins (resumed).
    _write(tmp_path / "tracked.jsonl", [_line("mug", 0, False, "timeout", 0.05, 5, 4), _line("mug", 1, False, "x"),
                                        _line("mug", 1, True, "success", 0.05, 5, 3),
                                        _line("box", 0, True, "success", 0.1, 4, 2)])
    rows = tet.compare(tet.read_trials(tmp_path / "cold.jsonl"), tet.read_trials(tmp_path / "tracked.jsonl"))
    mug, box = rows
    assert mug["category"] == "mug" and mug["cold"]["trials"] == mug["tracked"]["trials"] == 2
    assert mug["cold"]["successes"] == 1 and mug["tracked"]["successes"] == 1
    assert mug["differ"] == [(0, "success", "timeout"), (1, "no_grasp", "success")]
    assert mug["cold"]["ms_per_observation"] == pytest.approx(1e3 * 0.2 / 10)
    assert mug["tracked"]["tracked_fraction"] == pytest.approx(7 / 10)
    assert box["differ"] == [] and box["cold"]["ms_per_observation"] == pytest.approx(50.0)
    assert tet.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| mug | 1 / 1 (2) | 0 success -> timeout, 1 no_grasp -> success | 1 / 1, 1.00 | 20.0 / 10.0 | 0.00 / 0.70 |" in out
    assert "--disturb" not in out  # no disturbed pair of logs


def test_refuses_a_folder_without_both_logs(tmp_path):
    _write(tmp_path / "cold.jsonl", [_line("mug", 0, True)])
    with pytest.raises(SystemExit):
        tet.main([str(tmp_path)])


def test_pair_compares_any_two_logs_with_the_sign_test(tmp_path, capsys):
    # Six trials lost, none gained: p = 2 / 2**6 under equal success rates.
    _write(tmp_path / "a.jsonl", [_line("box", i, True) for i in range(8)])
    _write(tmp_path / "b.jsonl", [_line("box", i, i >= 6, "success" if i >= 6 else "collision", tracked=3) for i in range(8)])
    (row,) = tet.compare(tet.read_trials(tmp_path / "a.jsonl"), tet.read_trials(tmp_path / "b.jsonl"))
    assert (row["gained"], row["lost"]) == (0, 6) and row["p"] == pytest.approx(2 / 64)
    assert tet.main(["--pair", str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl")]) == 0
    out = capsys.readouterr().out
    assert "| box | 8 / 2 (8) |" in out
    assert "over the set above: 8 / 2 successes of 8 trials, gained / lost 0 / 6, p = 0.03" in out
    # Several pairs: one table each and a total over all of them.
    assert tet.main(["--pair", str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl"),
                     "--pair", str(tmp_path / "b.jsonl"), str(tmp_path / "a.jsonl")]) == 0
    assert "over the 2 sets above: 10 / 10 successes of 16 trials, gained / lost 6 / 6, p = 1.00" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # a missing log, or both ways of naming the logs
        tet.main(["--pair", str(tmp_path / "a.jsonl"), str(tmp_path / "missing.jsonl")])
    with pytest.raises(SystemExit):
        tet.main([str(tmp_path), "--pair", str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl")])
