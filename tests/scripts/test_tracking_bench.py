"""`scripts/tracking_bench.py` end to end on a small generated test set: it runs, reports each
checkpoint's tracking setting, and a bad setting is a one-line error."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sim.generate import GenerationConfig, generate

ROOT = Path(__file__).resolve().parents[2]


def run_bench(*args, cwd=ROOT):
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'scripts'}"}
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "tracking_bench.py"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_bench_reports_both_modes_and_the_prior_dims(tmp_path):
    generate(GenerationConfig(category="can", split="test", num=4, seed=2, shard_size=4, views_per_instance=2,
                              num_instances=2), tmp_path / "data" / "can-test", cache_dir=tmp_path / "objects")
    for dims in (None, "pose"):
        out = tmp_path / f"bench-{dims}.json"
        args = ["--categories", "can", "--data", str(tmp_path / "data"), "--objects", "2", "--views", "2",
                "--json", str(out)] + ([] if dims is None else ["--prior-dims", dims])
        result = run_bench(*args)
        assert result.returncode == 0, result.stderr[-2000:]
        row = json.loads(out.read_text())["can"]
        assert row["prior_dims"] == (dims or "rotation")  # the shipped can checkpoint's setting by default
        assert set(row) >= {"cold", "tracked"} and 0.0 <= row["tracked"]["tracked_fraction"] <= 1.0
        assert sum(row["tracked"]["refused_by"].values()) <= 2  # one later view per object
        assert f"tracked views take the prior's bins in: {dims or 'rotation'}" in result.stdout


@pytest.mark.slow
def test_a_bad_setting_or_a_missing_test_set_is_a_one_line_error(tmp_path):
    result = run_bench("--categories", "can", "--data", str(tmp_path), "--objects", "1")
    assert result.returncode != 0 and result.stderr.strip().splitlines() == [
        f"error: no test set at {tmp_path / 'can-test'} (scripts/generate_training_data.sh makes it)"]
    result = run_bench("--categories", "can", "--box-scale", "0")
    assert result.returncode != 0 and len(result.stderr.strip().splitlines()) == 1 and "box_scale" in result.stderr
