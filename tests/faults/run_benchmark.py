"""`python -m tests.faults.run_benchmark LOG JSON WORKERS`: the CLI's benchmark with fake episodes,
for tests that kill the whole process (the JSON is written as `flow6d benchmark` writes it)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from grasping.benchmark import benchmark
from tests.faults.helpers import fake_episode

CATEGORIES = ("can", "box")
EPISODES = 6
SEED = 11


def run(log: str | None, workers: int) -> dict:
    return benchmark(list(CATEGORIES), EPISODES, SEED, "oracle", workers=workers, log_path=log,
                     episode_fn=fake_episode)


if __name__ == "__main__":
    log, out, workers = sys.argv[1], sys.argv[2], int(sys.argv[3])
    Path(out).write_text(json.dumps(run(log, workers), indent=1) + "\n")
