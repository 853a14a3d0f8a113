"""Speed of the pieces on this machine: `python -m perception.bench [--threads 2] [--encoder default|sa1-norm|textbook|small]`.

Prints grouping ms per cloud, encoder ms at batch 1, Flow6D and regression s/step at batch 128
(wall and CPU time: with `--threads 1` the CPU figure is what a step costs on a shared machine),
and end-to-end estimator ms at batch 1 (median of repeats), on synthetic clouds.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from perception.config import EncoderConfig, Flow6DConfig, RegressionConfig, TrainConfig
from perception.encoder import PointNet2Encoder
from perception.estimator import Flow6DEstimator
from perception.processor import compute_grouping, prepare_dataset, to_torch
from perception.train import build_model

ENCODERS = {
    "default": EncoderConfig(),
    # The default with BatchNorm back in SA1 (what checkpoints before `sa1_norm` used).
    "sa1-norm": EncoderConfig(sa1_norm=True),
    # The classic PointNet++ SSG sizes (512 / 128 centroids, radius groups of 32 / 64 points).
    "textbook": EncoderConfig(sa1_centroids=512, sa1_neighbors=32, sa1_mlp=(64, 64, 128), sa2_centroids=128,
                              sa2_neighbors=64, sa2_mlp=(128, 128, 256), global_mlp=(256, 512, 1024)),
    "small": EncoderConfig(sa1_centroids=64, sa1_neighbors=16, sa1_mlp=(32, 64), sa2_centroids=16, sa2_neighbors=8,
                           sa2_mlp=(128,), global_mlp=(256,)),
}


def _median_ms(fn, repeats: int, clock=time.perf_counter) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = clock()
        fn()
        times.append((clock() - t) * 1e3)
    return float(np.median(times))


def _clouds(n: int, num_points: int) -> list[dict]:
    from tests.perception.synthetic import make_samples  # dev-only helper; bench is a dev tool

    return make_samples(n, seed=0, category="mug", num_points=num_points)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--encoder", choices=sorted(ENCODERS), default="default")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    enc = ENCODERS[args.encoder]
    samples = _clouds(args.batch, enc.num_points)
    pts = samples[0]["points"].astype(np.float32)
    print(f"encoder={args.encoder} threads={args.threads} params={sum(p.numel() for p in PointNet2Encoder(enc).parameters())}")
    print(f"grouping (FPS + kNN) per cloud: {_median_ms(lambda: compute_grouping(pts, enc), 20):.2f} ms")

    data = prepare_dataset(samples, "gravity", enc)
    batch = to_torch(data)
    one = {k: v[:1] for k, v in batch.items()}
    e = PointNet2Encoder(enc).eval()
    keys = ("idx1", "nbr1", "idx2", "nbr2")
    with torch.no_grad():
        ms = _median_ms(lambda: e(one["points"], *[one[k] for k in keys]), 20)
    print(f"encoder forward, batch 1: {ms:.2f} ms")

    for model_type in ("flow6d", "regression"):
        cfg = TrainConfig(out="-", model=model_type, flow6d=Flow6DConfig(encoder=enc), regression=RegressionConfig(encoder=enc), minutes=1)
        model = build_model(cfg, data).train()
        opt = torch.optim.AdamW(model.parameters(), lr=5e-4)

        def step() -> None:
            loss, _ = model.compute_loss(batch)  # type: ignore[operator]
            opt.zero_grad()
            loss.backward()
            opt.step()

        s = _median_ms(step, args.steps) / 1e3
        # CPU time of this process: what the step costs whatever else shares the machine.
        cpu = _median_ms(step, args.steps, time.process_time) / 1e3
        print(f"{model_type} train step, batch {args.batch}: {s:.2f} s wall, {cpu:.2f} CPU s  "
              f"(params {sum(p.numel() for p in model.parameters())})")
        est = Flow6DEstimator(model.eval())
        timings = []
        for i in range(15):
            timings.append(est.estimate(samples[i]["points"], T_world_cam=samples[i]["T_world_cam"], seed=i).timings_ms)
        med = {k: float(np.median([t[k] for t in timings[3:]])) for k in timings[0]}
        print(f"{model_type} estimate, batch 1 (median ms): " + "  ".join(f"{k} {v:.2f}" for k, v in med.items()))


if __name__ == "__main__":
    main()
