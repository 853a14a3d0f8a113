"""The training part of `tools.estimator_bench` runs end to end and reports each step's matmul work."""
from __future__ import annotations

import re

import torch

from tools.estimator_bench import _fresh, main, record_products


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


def test_products_are_recorded_with_their_layout_and_nothing_else():
    x, W = torch.randn(3, 5), torch.randn(4, 5)

    def work():
        y = torch.nn.functional.linear(x, W)  # a product
        z = (y.relu() + 1.0) @ W  # an elementwise pass (not recorded), then a product
        torch.mm(z, z.t(), out=out)  # into a kept buffer
        return torch.einsum("ij,kj->ik", z, z)

    out = torch.empty(3, 3)
    calls = record_products(work)
    assert [str(func) for func, _, _ in calls] == ["aten.linear.default", "aten.matmul.default", "aten.mm.out",
                                                   "aten.einsum.default"]
    assert calls[2][2]["out"].shape == (3, 3) and calls[2][2]["out"].data_ptr() != out.data_ptr()
    (_, (x_new, W_new), _), (_, (_, W_view), _), _, (_, (equation, (z1, z2)), _) = calls
    assert x_new.shape == x.shape and W_new.shape == W.shape and not torch.equal(x_new, x)
    assert W_view.stride() == W.stride() and equation == "ij,kj->ik" and z1.shape == (3, 5)
    for func, args, kwargs in calls:  # the fresh inputs replay
        func(*args, **kwargs)


def test_fresh_keeps_transposed_and_broadcast_layouts():
    t = _fresh(torch.Size([5, 3]), (1, 5), torch.float32)
    assert t.stride() == (1, 5)
    b = _fresh(torch.Size([4, 3]), (0, 1), torch.float64)
    assert b.stride() == (0, 1) and b.dtype == torch.float64 and torch.equal(b[0], b[3])


def test_throughput_pairs_each_batched_call_with_a_matmul_rate(capsys, tmp_path):
    threads = torch.get_num_threads()
    try:
        main(["--throughput", "--threads", "1", "--checkpoints", "mug-regression", "--repeats", "3", "--data", str(tmp_path)])
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    row = re.search(r"^mug-regression\s+(?:\d+ \(\s*\d+\)\s+){3}([\d.]+)\s+([\d.]+)\s+(\d+)\s+([\d.]+)%$", out, re.M)
    assert row, out
    mflop, rate, limit, ratio = (float(g) for g in row.groups())
    assert mflop == 76.6  # the regression's matmuls per object, as docs/speed.md counts them
    assert rate > 0 and 0 < ratio < 100  # a product-bound model cannot beat the matmul rate
    # The limit is the paired rate over the FLOPs, both printed to one decimal: it lies within what
    # the rounded figures allow (and is itself rounded to an integer).
    assert (rate - 0.05) * 1e3 / (mflop + 0.05) - 0.5 <= limit <= (rate + 0.05) * 1e3 / (mflop - 0.05) + 0.5
