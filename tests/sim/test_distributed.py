"""Ray as a backend (`sim.distributed`): the same shards, trials and rounds as the local worker
pools, a killed Ray worker's job retried, a job that kills every worker answered like the pools."""
from __future__ import annotations

import filecmp
import os
import threading
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from grasping.benchmark import benchmark, episode_seed  # noqa: E402
from sim.distributed import map_in_ray  # noqa: E402
from tests.faults.helpers import FAULT_DIR, double, fake_episode, kill_blocked_trial, no_setup  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow  # a local Ray takes seconds to start


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """One local two-CPU Ray for the module; its workers see the repository (the tests' stand-ins)
    and a fault folder, both through the environment they inherit at start."""
    faults = tmp_path_factory.mktemp("faults")
    saved = {k: os.environ.get(k) for k in (FAULT_DIR, "PYTHONPATH")}
    os.environ[FAULT_DIR] = str(faults)
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), saved["PYTHONPATH"]]))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield faults
    ray.shutdown()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_generate_on_ray_writes_the_bytes_of_two_workers(local_ray, tmp_path):
    from sim.generate import GenerationConfig, generate
    from sim.noise import DepthNoiseConfig

    config = GenerationConfig(category="can", num=8, seed=3, shard_size=2, views_per_instance=2, num_instances=2,
                              noise=DepthNoiseConfig(enabled=True))
    cache = tmp_path / "objects"
    a = generate(config, tmp_path / "workers", workers=2, cache_dir=cache)
    b = generate(config, tmp_path / "ray", cache_dir=cache, ray="local")
    assert a == b and len(a["shards"]) == 4
    names = sorted(p.name for p in (tmp_path / "workers").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "ray").iterdir())
    match, mismatch, errors = filecmp.cmpfiles(tmp_path / "workers", tmp_path / "ray", names, shallow=False)
    assert sorted(match) == names and not mismatch and not errors


def test_a_ray_worker_killed_mid_trial_is_retried_and_the_benchmark_matches(local_ray, tmp_path):
    faults = local_ray
    victim = episode_seed(11, "box", 1)
    (faults / f"block-{victim}").touch()
    result: dict = {}

    def go() -> None:
        result["summary"] = benchmark(["can", "box"], 3, 11, log_path=tmp_path / "b.jsonl", episode_fn=fake_episode,
                                      ray="local")

    thread = threading.Thread(target=go, daemon=True)
    thread.start()
    # Generous bounds: each Ray worker imports the library on start, which takes minutes on a
    # loaded 2-core machine. A benchmark thread still using Ray when the module's fixture shuts
    # Ray down takes the whole test process with it, so the join waits long before failing.
    pid = kill_blocked_trial(faults, victim, timeout=300.0)  # the retry runs normally
    thread.join(timeout=600)
    assert not thread.is_alive(), "the benchmark hung after a Ray worker was killed"
    assert int((faults / f"pid-{victim}").read_text()) != pid  # it ran again, elsewhere
    assert result["summary"] == benchmark(["can", "box"], 3, 11, episode_fn=fake_episode, workers=2,
                                          log_path=tmp_path / "w.jsonl")
    # The logs, rewritten in trial order, hold the same trials.
    strip = lambda path: [{k: v for k, v in __import__("json").loads(x).items() if k not in ("timings", "seconds")}
                          for x in path.read_text().splitlines()]
    assert strip(tmp_path / "b.jsonl") == strip(tmp_path / "w.jsonl")


def test_a_trial_that_kills_every_ray_worker_is_recorded_as_worker_died(local_ray, tmp_path):
    victim = episode_seed(5, "can", 0)
    (local_ray / f"kill-always-{victim}").touch()
    try:
        summary = benchmark(["can"], 2, 5, episode_fn=fake_episode, ray="local")
    finally:
        (local_ray / f"kill-always-{victim}").unlink()
    row = summary["per_category"]["can"]
    assert row["episodes"] == 2 and row["failures"].get("worker_died") == 1


def test_a_job_error_is_raised_as_itself(local_ray):
    assert sorted(map_in_ray([1, 2, 3], no_setup, (), double)) == [2, 4, 6]
    with pytest.raises(ValueError, match="negative job -1"):
        list(map_in_ray([1, -1], no_setup, (), double))
