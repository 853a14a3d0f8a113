"""Benchmark statistics and output: Wilson intervals on hand-made cases, JSON shape, determinism."""
from __future__ import annotations

import json

import pytest

from grasping.benchmark import benchmark, episode_seed, paired_sign_test, parse_categories, summarize, wilson_interval


def test_paired_sign_test_known_values():
    assert paired_sign_test(0, 0) == 1.0  # no outcome differs
    assert paired_sign_test(3, 4) == 1.0  # the most even split of 7 is capped at 1
    assert paired_sign_test(0, 6) == pytest.approx(2 / 64)
    assert paired_sign_test(9, 1) == pytest.approx(2 * 11 / 1024)  # P(X <= 1) of Binomial(10, 1/2), both tails
    assert paired_sign_test(1, 9) == paired_sign_test(9, 1)
    with pytest.raises(ValueError, match="gained, lost >= 0"):
        paired_sign_test(-1, 2)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(27.75, abs=0.01)
    lo, hi = wilson_interval(10, 10)
    assert lo == pytest.approx(72.25, abs=0.01) and hi == pytest.approx(100.0)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(23.66, abs=0.01) and hi == pytest.approx(76.34, abs=0.01)
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(78.64, abs=0.01) and hi == pytest.approx(95.65, abs=0.01)
    assert wilson_interval(0, 0) == (0.0, 100.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_summary_structure_and_rates():
    lines = [
        {"category": "can", "index": 0, "success": True, "reason": "success"},
        {"category": "can", "index": 1, "success": False, "reason": "slip"},
        {"category": "can", "index": 2, "success": False, "reason": "slip"},
        {"category": "can", "index": 3, "success": True, "reason": "success"},
        {"category": "drawer", "index": 0, "success": False, "reason": "ik_failure"},
    ]
    s = summarize(lines, ["can", "drawer"], "oracle")
    assert s["estimator"] == "oracle"
    can = s["per_category"]["can"]
    assert (can["episodes"], can["successes"], can["success_rate"]) == (4, 2, 50.0)
    assert can["failures"] == {"slip": 2}
    assert can["ci95"] == list(wilson_interval(2, 4))
    assert s["per_category"]["drawer"]["failures"] == {"ik_failure": 1}
    assert s["overall"]["episodes"] == 5 and s["overall"]["successes"] == 2
    assert s["overall"]["pick_mean_success_rate"] == 50.0 and s["overall"]["open_mean_success_rate"] == 0.0
    assert "neighbours" not in can  # single-object episodes


def test_summary_says_what_became_of_the_neighbours_amid_clutter():
    def line(success, off, moved):
        return {"category": "drawer", "success": success, "reason": "success" if success else "stuck",
                "info": {"neighbours": 3.0, "neighbours_off_table": off, "neighbours_moved_cm": moved}}

    lines = [line(True, 0.0, 0.1), line(True, 1.0, 9.0), line(True, 0.0, 3.0), line(False, 2.0, 0.0)]
    block = summarize(lines, ["drawer"], "oracle")["per_category"]["drawer"]["neighbours"]
    assert block == {"episodes": 4, "successes_with_one_off_table": 1, "episodes_with_one_off_table": 2,
                     "successes_with_one_moved_2cm": 2}


def test_categories_and_seeds():
    assert len(parse_categories("all")) == 10
    assert parse_categories("can, box") == ["can", "box"]
    with pytest.raises(ValueError, match="unknown category"):
        parse_categories("can,teapot")
    assert episode_seed(0, "can", 1) == episode_seed(0, "can", 1) != episode_seed(0, "can", 2)


def test_benchmark_writes_json_lines_and_repeats(tmp_path):
    log = tmp_path / "trials.jsonl"
    a = benchmark(["box"], 2, seed=5, log_path=log)
    rows = [json.loads(l) for l in log.read_text().splitlines()]
    assert [r["index"] for r in rows] == [0, 1]
    assert {"category", "index", "seed", "success", "reason", "detail", "info", "timings", "estimator"} <= set(rows[0])
    assert a["per_category"]["box"]["episodes"] == 2
    json.dumps(a)  # JSON-ready
    b = benchmark(["box"], 2, seed=5)
    assert a["per_category"] == b["per_category"]


def test_missing_checkpoint_is_counted_not_raised(tmp_path):
    s = benchmark(["mug"], 1, seed=0, estimator="flow6d", checkpoint_dir=str(tmp_path))
    assert s["per_category"]["mug"]["failures"] == {"bad_input": 1}


# One benchmark trial in a fresh process (the one-worker path, which sets up the job as a worker
# does) and the same trial's seed through `flow6d episode`, in another: prints each outcome.
_TRIAL = """
import json, sys
from grasping.benchmark import Trial, episode_seed, run_trials
category, index = sys.argv[1], int(sys.argv[2])
print(json.dumps(next(run_trials([Trial(category, index, episode_seed(0, category, index))], "flow6d"))))
"""


@pytest.mark.slow
def test_flow6d_episode_replays_a_benchmark_trial_from_its_seed():
    # Benchmark seed 0, eyeglasses trial 40: its grasp is on the edge of the close phase's timeout,
    # and with torch's default two threads (the episode command before it set one) the shipped
    # estimates rounded differently enough to hold instead of timing out.
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]

    def outcome(cmd: list[str]) -> dict:
        run = subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=300)  # a failed episode exits 1
        assert run.stdout.strip(), run.stderr[-2000:]
        row = json.loads(run.stdout.strip().splitlines()[-1])
        return {k: row[k] for k in ("success", "reason", "seed", "detail", "info")}

    trial = outcome([sys.executable, "-c", _TRIAL, "eyeglasses", "40"])
    episode = outcome([sys.executable, "-c", "import sys; from flow6d_cli.main import main; sys.exit(main(sys.argv[1:]))",
                       "episode", "--category", "eyeglasses", "--seed", str(trial["seed"]), "--estimator", "flow6d",
                       "--json"])
    assert trial["seed"] == episode_seed(0, "eyeglasses", 40)
    assert episode == trial
