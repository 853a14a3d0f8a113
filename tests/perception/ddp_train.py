"""A tiny training run for `torchrun` (tests/perception/test_ddp.py): OUT STEPS [stream]."""
from __future__ import annotations

import dataclasses
import faulthandler
import sys

import torch
import torch.distributed as dist

from perception.train import train
from tests.perception.conftest import tiny_train
from tests.perception.synthetic import make_samples

if __name__ == "__main__":
    faulthandler.enable()  # an abort (SIGABRT) prints every thread's Python stack to stderr
    out, steps = sys.argv[1], int(sys.argv[2])
    stream = len(sys.argv) > 3 and sys.argv[3] == "stream"
    torch.set_num_threads(1)
    samples = make_samples(48, seed=0, category="mug", num_points=300)
    config = dataclasses.replace(tiny_train(out, max_steps=steps, log_every=1, checkpoint_every_s=0.0, seed=2),
                                 stream=stream, stream_workers=0, stream_label_samples=24)
    result = train(config, samples=samples)
    # Training left the process group it joined: exiting with it alive can abort the process.
    print(f"rank done {result.steps}, group {'open' if dist.is_initialized() else 'closed'}", flush=True)
