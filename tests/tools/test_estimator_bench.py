"""The training part of `tools.estimator_bench` runs end to end and reports each step's matmul work."""
from __future__ import annotations

import re

import torch

from tools.estimator_bench import main


def test_training_bench_reports_step_time_and_matmul_work(capsys):
    threads = torch.get_num_threads()
    try:
        main(["--threads", "1", "--steps", "1", "--batch", "8", "--encoder", "small"])
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    assert re.search(r"^matmul [\d.]+ GFLOP/s", out, re.M)
    work = {}
    for model in ("flow6d", "regression"):
        line = re.search(rf"^{model} train step, batch 8: ([\d.]+) s wall, .* (\d+) samples/s .*?([\d.]+) GFLOP in matmuls",
                         out, re.M)
        assert line, out
        work[model] = float(line.group(3))
        assert work[model] > 0
        assert re.search(rf"^{model} estimate, batch 1 \(median ms\): preprocess", out, re.M)
    # Flow6D encodes the observed and the canonicalized cloud in a step, the baseline one of them.
    assert work["flow6d"] > work["regression"]
