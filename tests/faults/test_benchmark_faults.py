"""Benchmark faults: a worker killed mid-trial, the whole benchmark killed and resumed, foreign logs."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from grasping.benchmark import MAX_ATTEMPTS, benchmark, episode_seed
from tests.faults import run_benchmark
from tests.faults.helpers import FAULT_DIR, SLEEP, fake_episode, kill_blocked_trial, wait_for

ROOT = Path(__file__).resolve().parents[2]


def test_worker_killed_externally_is_retried_and_benchmark_finishes(tmp_path, monkeypatch):
    """The issue's row: `kill -9` one worker of a 2-worker benchmark; it used to hang forever."""
    monkeypatch.setenv(FAULT_DIR, str(tmp_path))
    victim = episode_seed(11, "box", 1)
    (tmp_path / f"block-{victim}").touch()
    result: dict = {}

    def go() -> None:
        result["summary"] = benchmark(["can", "box"], 3, 11, workers=2, log_path=tmp_path / "b.jsonl",
                                      episode_fn=fake_episode)

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    pid = kill_blocked_trial(tmp_path, victim)  # the retry runs normally
    thread.join(timeout=60)
    assert not thread.is_alive(), "the benchmark hung after a worker was killed"
    wait_for(tmp_path / f"pid-{victim}")  # the trial did run again
    assert int((tmp_path / f"pid-{victim}").read_text()) != pid
    clean = benchmark(["can", "box"], 3, 11, episode_fn=fake_episode)
    assert result["summary"] == clean  # the retried trial's outcome is its normal one


def test_trial_that_kills_every_worker_is_recorded_as_worker_died(tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT_DIR, str(tmp_path))
    victim = episode_seed(11, "can", 2)
    (tmp_path / f"kill-always-{victim}").touch()
    log = tmp_path / "b.jsonl"
    s = benchmark(["can", "box"], 3, 11, workers=2, log_path=log, episode_fn=fake_episode)
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(rows) == 6
    dead = [r for r in rows if r["reason"] == "worker_died"]
    assert [(r["category"], r["index"]) for r in dead] == [("can", 2)]
    assert f"died {MAX_ATTEMPTS} times" in dead[0]["detail"] and "signal 9" in dead[0]["detail"]
    assert s["per_category"]["can"]["failures"].get("worker_died") == 1
    assert s["per_category"]["box"] == benchmark(["box"], 3, 11, episode_fn=fake_episode)["per_category"]["box"]


def _spawn(log: Path, out: Path, workers: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           SLEEP: "0.15"}
    return subprocess.Popen([sys.executable, "-m", "tests.faults.run_benchmark", str(log), str(out), str(workers)],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _lines(log: Path) -> int:
    return log.read_bytes().count(b"\n") if log.exists() else 0


@pytest.mark.parametrize("workers", [1, 2])
def test_benchmark_killed_three_times_resumes_to_the_same_json(tmp_path, workers):
    """kill -9 the benchmark at three points, rerun it each time: same JSON as an uninterrupted run."""
    total = len(run_benchmark.CATEGORIES) * run_benchmark.EPISODES
    log, out = tmp_path / "b.jsonl", tmp_path / "b.json"
    kept = []
    for at in (2, 5, 8):
        proc = _spawn(log, out, workers)
        deadline = time.monotonic() + 60
        while _lines(log) < at and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
        kept.append(_lines(log))
        assert not out.exists()
    assert kept[0] >= 2 and kept == sorted(kept) and kept[-1] < total  # nothing finished was lost
    proc = _spawn(log, out, workers)
    assert proc.wait(timeout=60) == 0, proc.stderr.read().decode()[-2000:]
    proc.stderr.close()
    uninterrupted = tmp_path / "clean.json"
    proc = _spawn(tmp_path / "clean.jsonl", uninterrupted, workers)
    assert proc.wait(timeout=60) == 0
    proc.stderr.close()
    assert out.read_bytes() == uninterrupted.read_bytes()
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(r["category"], r["index"]) for r in rows] == [
        (c, i) for c in run_benchmark.CATEGORIES for i in range(run_benchmark.EPISODES)]


def test_resume_drops_a_half_written_last_line(tmp_path):
    log = tmp_path / "b.jsonl"
    full = run_benchmark.run(str(log), 1)
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])  # killed inside a write
    assert run_benchmark.run(str(log), 1) == full
    assert len(log.read_text().splitlines()) == len(lines)


def test_log_of_another_configuration_is_refused(tmp_path):
    log = tmp_path / "b.jsonl"
    benchmark(["box"], 2, 5, log_path=log, episode_fn=fake_episode)
    before = log.read_bytes()
    with pytest.raises(ValueError, match=r"another benchmark configuration \(seed 5 vs 6\)") as err:
        benchmark(["box"], 2, 6, log_path=log, episode_fn=fake_episode)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="episodes 2 vs 3"):
        benchmark(["box"], 3, 5, log_path=log, episode_fn=fake_episode)
    assert log.read_bytes() == before  # nothing mixed in
