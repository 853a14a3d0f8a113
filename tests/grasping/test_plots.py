"""Benchmark charts: PNGs per estimator and per category, from a summary or from a real tiny run."""
from __future__ import annotations

import json

from grasping.benchmark import summarize
from grasping.plots import REASON_COLORS, plot_benchmark
from grasping.types import Reason

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _lines():
    out = [{"category": "laptop", "index": i, "success": i < 7, "reason": "success" if i < 7 else r}
           for i, r in enumerate(["", "", "", "", "", "", "", "ik_failure", "collision", "ik_failure"])]
    out += [{"category": "can", "index": i, "success": True, "reason": "success"} for i in range(4)]
    return out


def test_plots_are_written_per_category_and_estimator(tmp_path):
    summary = summarize(_lines(), ["laptop", "can"], "oracle")
    paths = plot_benchmark(summary, tmp_path / "plots")
    names = sorted(p.name for p in paths)
    assert names == ["benchmark-oracle.png", "can-oracle.png", "laptop-oracle.png"]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 2000  # a real image, not an empty file


def test_every_failure_reason_has_its_own_colour():
    failures = [r.value for r in Reason if r is not Reason.SUCCESS]
    assert set(REASON_COLORS) == set(failures)
    assert len(set(REASON_COLORS.values())) == len(failures)


def test_benchmark_cli_writes_plots(tmp_path, capsys):
    from flow6d_cli.main import main

    out = tmp_path / "bench.json"
    assert main(["benchmark", "--categories", "box", "--episodes", "1", "--seed", "0", "--estimator", "oracle",
                 "--json", str(out), "--workers", "1", "--plots", str(tmp_path / "plots")]) == 0
    summary = json.loads(out.read_text())
    assert summary["per_category"]["box"]["episodes"] == 1
    assert (tmp_path / "plots" / "benchmark-oracle.png").read_bytes()[:8] == PNG_MAGIC
    assert (tmp_path / "plots" / "box-oracle.png").read_bytes()[:8] == PNG_MAGIC
    printed = capsys.readouterr().out
    assert "plot: " in printed and "[Wilson 95 % interval]" in printed  # the table says what its bracket is
