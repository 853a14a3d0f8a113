"""Streaming training (`perception.stream`): which samples each batch holds, determinism across
resumes and loader workers, bounded shard reads, and a training run on streamed batches."""
from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch

from perception.stream import BatchPlan, StreamedBatches, shard_ranges, stream_batches
from perception.train import ConcatSamples, paths_for, train
from tests.perception.conftest import tiny_encoder, tiny_train


def plan(n=100, B=16, group=2, seed=0, shard=10):
    return BatchPlan(tuple((a, min(a + shard, n)) for a in range(0, n, shard)), n, B, group, seed)


def test_an_epoch_holds_every_sample_once_and_batches_keep_to_a_few_shards():
    p = plan()
    assert p.per_epoch == 6
    batches = [p.batch(j) for j in range(p.per_epoch)]
    seen = np.concatenate(batches)
    assert len(seen) == len(set(seen.tolist())) == 96  # 100 // 16 batches; 4 samples wait for the next epoch
    # A shuffle group is two shards of ten: a batch of 16 touches at most four shards.
    assert all(len(set((b // 10).tolist())) <= 4 for b in batches)
    # The next epoch draws another order; the same epoch is the same order every time.
    assert not np.array_equal(p.batch(0), p.batch(p.per_epoch))
    assert np.array_equal(p.batch(7), plan().batch(7))
    assert not np.array_equal(p.batch(0), plan(seed=1).batch(0))


def test_shard_ranges_follow_the_folders_and_their_shards():
    a = [{"i": i} for i in range(70)]
    b = [{"i": i} for i in range(5)]
    assert shard_ranges(a) == [(0, 64), (64, 70)]
    assert shard_ranges(ConcatSamples([a, b])) == [(0, 64), (64, 70), (70, 75)]


def test_a_streamed_batch_depends_only_on_seed_and_index(samples):
    p = plan(n=len(samples), B=8, group=2, shard=8)
    enc = tiny_encoder()
    batches = StreamedBatches(samples, p, "camera", enc)
    a = batches[3]
    b = StreamedBatches(samples, p, "camera", enc)[3]
    assert a["points"].shape == (8, enc.num_points, 3)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    # Read in order from index 2 by a loader worker, batch 3 is the same arrays.
    it = stream_batches(batches, 2, workers=1)
    next(it)
    c = next(it)
    assert all(np.array_equal(a[k], c[k]) for k in a)
    # Occlusion draws per batch, so a cut batch differs from the plain one, reproducibly.
    cut = StreamedBatches(samples, p, "camera", enc, occluded_fraction=1.0)
    assert not np.array_equal(cut[3]["points"], a["points"])
    assert np.array_equal(cut[3]["points"], StreamedBatches(samples, p, "camera", enc, 1.0)[3]["points"])


class Killed(BaseException):
    """Stands in for SIGKILL: not an Exception, so nothing on the way catches it."""


def test_streamed_training_resumes_on_the_batches_of_an_uninterrupted_run(samples, tmp_path, monkeypatch):
    from perception import checkpoint as ckpt_io

    def config(out, workers):
        return dataclasses.replace(tiny_train(out, max_steps=6, log_every=1, seed=4, checkpoint_every_s=0.0,
                                              num_threads=1), stream=True, stream_label_samples=20,
                                   stream_workers=workers)

    clean = tmp_path / "clean" / "mug.pt"
    train(config(clean, 0), samples=samples)
    real_save = ckpt_io.atomic_torch_save

    def save_then_die(obj, path):
        if "step" in obj and obj["step"] == 3:
            real_save(obj, path)
            raise Killed
        return real_save(obj, path)

    out = tmp_path / "killed" / "mug.pt"
    monkeypatch.setattr(ckpt_io, "atomic_torch_save", save_then_die)
    with pytest.raises(Killed):
        train(config(out, 1), samples=samples)
    monkeypatch.setattr(ckpt_io, "atomic_torch_save", real_save)
    train(config(out, 1), samples=samples)  # resumed at step 3, with a loader worker

    def losses(path):
        return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in csv.DictReader(open(paths_for(path)[2]))]

    a, b = losses(clean), losses(out)
    assert [int(r["step"]) for r in b] == list(range(1, 7))
    assert a == b  # step for step, the same batches and the same losses
    state = torch.load(paths_for(out)[1], weights_only=True)
    assert state["batch_perm"] is None  # the in-memory path's epoch order plays no part here
    # Streaming is not the in-memory path: it prepares and orders the batches its own way.
    train(dataclasses.replace(config(tmp_path / "mem" / "mug.pt", 0), stream=False), samples=samples)
    assert losses(tmp_path / "mem" / "mug.pt")[1:] != a[1:]


def test_bad_stream_settings_are_one_line_errors():
    from perception.config import TrainConfig

    with pytest.raises(ValueError, match="stream_workers must be >= 0"):
        TrainConfig(stream_workers=-1)
    with pytest.raises(ValueError, match="at least one batch"):
        plan(n=10, B=16)


@pytest.mark.slow
def test_flow6d_train_streams_two_dataset_folders_from_their_shards(tmp_path):
    import torch

    from flow6d_cli.main import main
    from sim.generate import GenerationConfig, generate
    from sim.noise import DepthNoiseConfig

    cache = tmp_path / "objects"
    for name, seed in (("a", 0), ("b", 1)):
        generate(GenerationConfig(category="can", num=8, seed=seed, shard_size=4, views_per_instance=2,
                                  num_instances=2, noise=DepthNoiseConfig(enabled=False)), tmp_path / name, cache_dir=cache)
    ckpt = tmp_path / "can.pt"
    assert main(["train", "--category", "can", "--data", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(ckpt),
                 "--max-steps", "3", "--minutes", "5", "--batch-size", "4", "--stream", "--stream-workers", "1",
                 "--no-progress", "--threads", "1"]) == 0
    stats = torch.load(ckpt, map_location="cpu", weights_only=False)["train_stats"]
    assert stats["steps"] == 3 and stats["num_samples"] == 16


def test_with_strays_replaces_two_percent_of_the_cloud_and_labels_them_off_the_object():
    from perception.perturb import stray_points, with_strays
    from sim.seeding import make_rng

    points = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    labels = np.random.default_rng(1).integers(0, 3, size=1000)
    row = {"points": points, "part_labels": labels, "category": "laptop"}
    out = with_strays(row, make_rng("t", 0))
    moved = np.flatnonzero(np.any(out["points"] != points, axis=1))
    assert len(moved) == 20 and out["points"].dtype == np.float32
    assert np.all(out["part_labels"][moved] == -1)
    keep = np.setdiff1d(np.arange(1000), moved)
    assert np.array_equal(out["part_labels"][keep], labels[keep])
    assert row["points"] is points and not np.any(labels == -1)  # the sample itself is untouched
    # The same draw as the stray-points test sets' perturbation.
    assert np.array_equal(out["points"], stray_points(points, make_rng("t", 0)))


def test_stray_points_keep_the_draw_order_of_the_perturbed_test_sets():
    from perception.perturb import stray_points

    p = np.random.default_rng(3).uniform(-1, 1, size=(500, 3))
    rng = np.random.default_rng(9)
    idx = rng.choice(500, 10, replace=False)
    expect = p.copy()
    expect[idx] = rng.uniform(p.min(0) - (p.max(0) - p.min(0)) / 2, p.max(0) + (p.max(0) - p.min(0)) / 2, size=(10, 3))
    assert np.array_equal(stray_points(p, np.random.default_rng(9)), expect)


def test_streamed_strays_draw_per_batch_and_keep_the_samples_poses(samples):
    p = plan(n=len(samples), B=8, group=2, shard=8)
    enc = tiny_encoder()
    plain = StreamedBatches(samples, p, "camera", enc)[3]
    noisy = StreamedBatches(samples, p, "camera", enc, stray_fraction=1.0)[3]
    assert not np.array_equal(noisy["points"], plain["points"])
    assert np.array_equal(noisy["points"], StreamedBatches(samples, p, "camera", enc, stray_fraction=1.0)[3]["points"])
    assert np.array_equal(StreamedBatches(samples, p, "camera", enc, stray_fraction=0.0)[3]["points"], plain["points"])
    # The poses are the samples' own: the same rotations, and the same camera-frame positions
    # once the translation, relative to the (moved) cloud centroid, is put back.
    assert np.array_equal(plain["R"], noisy["R"]) and not np.allclose(plain["centroid"], noisy["centroid"])

    def position(d):
        return np.einsum("bpi,bij->bpj", d["t"], d["R_work_cam"]) + d["centroid"][:, None]

    assert np.allclose(position(plain), position(noisy), atol=1e-6)


def test_stray_points_need_a_streamed_run_and_a_probability():
    from perception.config import TrainConfig

    with pytest.raises(ValueError, match="needs stream"):
        TrainConfig(stray_points=0.3, max_steps=1)
    with pytest.raises(ValueError, match="stray_points must be in"):
        TrainConfig(stray_points=1.5, stream=True, max_steps=1)
    assert TrainConfig(stray_points=0.3, stream=True, max_steps=1).stray_points == 0.3


def test_a_streamed_run_with_stray_points_trains_and_records_them(samples, tmp_path):
    from perception import checkpoint as ckpt_io

    out = tmp_path / "mug.pt"
    cfg = dataclasses.replace(tiny_train(out, max_steps=2, num_threads=1), stream=True, stream_label_samples=20,
                              stream_workers=0, stray_points=0.5)
    train(cfg, samples=samples)
    state = torch.load(paths_for(str(out))[1], map_location="cpu", weights_only=True)
    assert state["step"] == 2 and state["train_config"]["stray_points"] == 0.5
    assert ckpt_io.load(str(out)).model is not None
