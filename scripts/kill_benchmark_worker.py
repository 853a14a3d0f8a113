"""The issue-17 repro by hand: `kill -9` one worker of a real 2-worker oracle benchmark.

    python scripts/kill_benchmark_worker.py OUT_DIR [DELAY_S] [TIMEOUT_S]

Runs `flow6d benchmark --categories can,box --episodes 4 --seed 11 --estimator oracle --workers 2
--json OUT_DIR/b.json` (with this interpreter and environment), kills one worker DELAY_S seconds
(default 12) after both have started, and reports whether the benchmark finished within
TIMEOUT_S (default 300) or hung (then it and its workers are killed). Linux only (/proc).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    out = Path(sys.argv[1])
    delay = float(sys.argv[2]) if len(sys.argv) > 2 else 12.0
    timeout = float(sys.argv[3]) if len(sys.argv) > 3 else 300.0
    out.mkdir(parents=True, exist_ok=True)
    for f in out.glob("b.json*"):
        f.unlink()
    cmd = [sys.executable, "-m", "flow6d_cli.main", "benchmark", "--categories", "can,box", "--episodes", "4",
           "--seed", "11", "--estimator", "oracle", "--workers", "2", "--json", str(out / "b.json")]
    t0 = time.time()
    driver = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    def workers() -> list[int]:
        kids: list[int] = []
        for task in Path(f"/proc/{driver.pid}/task").glob("*"):
            kids += [int(k) for k in (task / "children").read_text().split()]
        return [k for k in kids if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]

    while len(workers()) < 2:
        time.sleep(0.1)
    time.sleep(delay)
    victim = workers()[0]
    os.kill(victim, signal.SIGKILL)
    print(f"killed worker {victim} at {time.time() - t0:.0f} s")
    try:
        stdout, _ = driver.communicate(timeout=timeout)
        print(f"benchmark exited {driver.returncode} after {time.time() - t0:.0f} s")
        print(stdout, end="")
    except subprocess.TimeoutExpired:
        print(f"benchmark still running after {time.time() - t0:.0f} s: hung")
        for w in workers():
            os.kill(w, signal.SIGKILL)
        driver.kill()


if __name__ == "__main__":
    main()
