"""Benchmark success rates as scalar series, read back with rerun's reader."""
from recording import open_recorder, paths, read_component, read_recording
from recording.benchmarks import log_benchmark_trials


def test_running_success_rate_per_category(tmp_path):
    trials = [  # out of order, as parallel workers finish
        {"category": "can", "index": 1, "success": False},
        {"category": "can", "index": 0, "success": True},
        {"category": "mug", "index": 0, "success": True},
        {"category": "can", "index": 2, "success": True},
    ]
    path = tmp_path / "bench.rrd"
    with open_recorder(save=path, kind="benchmark") as rec:
        log_benchmark_trials(rec, trials)
    summary = read_recording(path)
    can = summary.entities[paths.benchmark_success_rate("can")]
    assert can.times(paths.EPISODE) == [0, 1, 2]
    values = [float(v[0]) for v in read_component(path, paths.benchmark_success_rate("can"), "Scalars:scalars")]
    assert values == [100.0, 50.0, 200.0 / 3]
    assert summary.entities[paths.benchmark_success_rate("mug")].times(paths.EPISODE) == [0]


def test_benchmark_record_end_to_end(tmp_path):
    import contextlib
    import io
    import json

    from flow6d_cli.main import main

    out, rrd = tmp_path / "bench.json", tmp_path / "bench.rrd"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["benchmark", "--categories", "box", "--episodes", "1", "--seed", "0", "--json", str(out),
                     "--record", str(rrd)]) == 0
    rate = json.loads(out.read_text())["per_category"]["box"]["success_rate"]
    s = read_recording(rrd)
    assert s[paths.benchmark_success_rate("box")].times(paths.EPISODE) == [0]
    assert [float(v[0]) for v in read_component(rrd, paths.benchmark_success_rate("box"), "Scalars:scalars")] == [rate]
    assert s.views == [("TimeSeries", paths.BENCHMARK)]  # a benchmark file shows its series and nothing else
