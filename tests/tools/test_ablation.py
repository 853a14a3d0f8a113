"""The K x N ablation command on a tiny simulator dataset."""
import json

import pytest

from tools.ablation import main, run
from sim.generate import GenerationConfig, generate
from sim.noise import DepthNoiseConfig

TINY = ("flow6d.encoder.sa1_centroids=32", "flow6d.encoder.sa2_centroids=8", "flow6d.encoder.sa2_neighbors=8",
        "flow6d.dfm.hidden=32", "flow6d.cfm.hidden=32", "flow6d.cfm.anchor_steps=2", "batch_size=4")


@pytest.fixture(scope="module")
def box_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("box")
    for split, seed in (("train", 0), ("test", 1)):
        generate(GenerationConfig(category="box", split=split, num=6, seed=seed, shard_size=6, views_per_instance=2,
                                  num_instances=3, noise=DepthNoiseConfig(enabled=False)), root / split,
                 cache_dir=root / "objects")
    return root


def test_ablation_trains_one_model_per_k_and_scores_every_n(box_data, tmp_path):
    out = tmp_path / "abl"
    res = run(str(box_data / "train"), str(box_data / "test"), out, minutes=0, bins=(24, 36), top_ns=(1, 3),
              max_samples=6, overrides=TINY, max_steps=1)
    assert [(r["num_bins"], r["top_n"]) for r in res["rows"]] == [(24, None), (24, 1), (24, 3), (36, None), (36, 1), (36, 3)]
    assert (out / "K24.pt").is_file() and (out / "K36.pt").is_file()
    assert json.loads((out / "ablation.json").read_text())["category"] == "box"
    for K in (24, 36):
        n1, n3 = (next(r["metrics"] for r in res["rows"] if r["num_bins"] == K and r["top_n"] == n) for n in (1, 3))
        # The same sampler draws feed every N, so the true bins can only enter a larger top-N.
        assert n3["gt_in_topn_rot"] >= n1["gt_in_topn_rot"] and n3["gt_in_topn_trans"] >= n1["gt_in_topn_trans"]
    # Rerunning resumes the finished runs instead of training again.
    again = run(str(box_data / "train"), str(box_data / "test"), out, minutes=0, bins=(24,), top_ns=(1,),
                max_samples=6, overrides=TINY, max_steps=1)
    assert again["train"]["24"]["steps"] == 1


def test_ablation_rejects_n_larger_than_k(box_data, tmp_path):
    with pytest.raises(SystemExit, match="every N must be at most every K"):
        main(["--train", str(box_data / "train"), "--test", str(box_data / "test"), "--out", str(tmp_path),
              "--bins", "4", "--top-n", "5"])
