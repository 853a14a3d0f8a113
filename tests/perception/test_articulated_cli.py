"""End to end on simulator data: `flow6d train` / `flow6d evaluate` for articulated categories."""
import json

import pytest

from flow6d_cli.main import main
from sim.generate import GenerationConfig, generate
from sim.noise import DepthNoiseConfig


@pytest.mark.slow
@pytest.mark.parametrize("category", ["laptop", "drawer"])
def test_train_and_evaluate_cli_articulated(category, tmp_path):
    cache = tmp_path / "objects"
    for split, seed in (("train", 0), ("test", 1)):
        generate(GenerationConfig(category=category, split=split, num=6, seed=seed, shard_size=6, views_per_instance=2,
                                  num_instances=3, noise=DepthNoiseConfig(enabled=False)), tmp_path / split, cache_dir=cache)
    for model in ("flow6d", "regression"):
        ckpt = tmp_path / f"{model}.pt"
        assert main(["train", "--category", category, "--data", str(tmp_path / "train"), "--out", str(ckpt), "--model", model,
                     "--debug", "--batch-size", "4", "--no-progress", "--threads", "1"]) == 0
        out = tmp_path / f"{model}.json"
        assert main(["evaluate", "--checkpoint", str(ckpt), "--data", str(tmp_path / "test"), "--json", str(out),
                     "--threads", "1"]) == 0
        rep = json.loads(out.read_text())
        n_parts, n_joints = {"laptop": (2, 1), "drawer": (4, 3)}[category]
        assert len(rep["parts"]) == n_parts and len(rep["joints"]) == n_joints
        assert rep["latency_ms"]["joints"] > 0
        if category == "drawer":
            assert {j["state_unit"] for j in rep["joints"]} == {"m"}
