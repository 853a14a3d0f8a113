"""Data-parallel training with two CPU processes (`torchrun --nproc-per-node 2`, gloo): it runs,
keeps one model, writes one log, and resumes."""
from __future__ import annotations

import csv
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def torchrun(nproc: int, log_dir: Path, *args: str) -> subprocess.CompletedProcess:
    """The tiny training run under `torchrun`; each rank's output is also kept under `log_dir`."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(nproc), "--master-addr", "127.0.0.1",
           "--master-port", str(_free_port()), "--log-dir", str(log_dir), "--tee", "3",
           str(ROOT / "tests" / "perception" / "ddp_train.py"), *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)


def ranks_stderr(log_dir: Path) -> str:
    """The tail of every rank's stdout and stderr, for a failed run's message (stdout says whether
    the rank finished training; stderr holds the Python stacks of an abort)."""
    logs = sorted(log_dir.rglob("stdout.log")) + sorted(log_dir.rglob("stderr.log"))
    return "\n".join(f"--- {f.relative_to(log_dir)}\n{f.read_text()[-3000:]}" for f in logs)


def rows(out: Path) -> list[dict]:
    with open(out.with_suffix(".loss.csv"), newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize("stream", [False, True])
def test_two_processes_train_one_model_and_resume(tmp_path, stream):
    out = tmp_path / "mug.pt"
    extra = ["stream"] if stream else []
    first = torchrun(2, tmp_path / "logs-first", str(out), "3", *extra)
    assert first.returncode == 0, first.stderr[-1000:] + ranks_stderr(tmp_path / "logs-first")
    assert first.stdout.count("rank done 3, group closed") == 2
    state = torch.load(str(out) + ".state", map_location="cpu", weights_only=True)
    assert state["world_size"] == 2 and state["step"] == 3 and len(state["torch_rng_ranks"]) == 2
    assert not torch.equal(state["torch_rng_ranks"][0], state["torch_rng_ranks"][1])  # each rank its own noise
    assert [int(r["step"]) for r in rows(out)] == [1, 2, 3]  # one log, written by rank 0
    again = torchrun(2, tmp_path / "logs-again", str(out), "5", *extra)  # resumes at step 3
    assert again.returncode == 0, again.stderr[-1000:] + ranks_stderr(tmp_path / "logs-again")
    assert again.stdout.count("rank done 5, group closed") == 2
    assert [int(r["step"]) for r in rows(out)] == [1, 2, 3, 4, 5]
    stats = torch.load(out, map_location="cpu", weights_only=False)["train_stats"]
    assert stats["steps"] == 5 and stats["processes"] == 2
    # A run of two processes is not resumed by one.
    alone = subprocess.run([sys.executable, str(ROOT / "tests" / "perception" / "ddp_train.py"), str(out), "6", *extra],
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=600)
    assert alone.returncode != 0 and "resume it with as many" in alone.stderr
