"""One sampler step eager and under `torch.compile`: is compiling the sampler loops worth it here?

    python scripts/compile_sampler_step.py [--checkpoint assets/checkpoints/mug.pt] [--rows 3 96] [--threads 2]

A DFM step (the conditioned head's logits, softmax) and a CFM step (the conditioned velocity) on
`rows` rows (3: one cloud at H = 3; 96: 32 clouds), timed as the median of 7 blocks of 200 calls,
eager and compiled (inductor, shapes static); prints the compile time and the largest difference
between the two outputs. Inference mode, random features: the arithmetic does not depend on them.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch

from perception.cfm import ConditionedVelocity
from perception.dfm import ConditionedDFM
from perception.estimator import Flow6DEstimator


def per_call_ms(fn, *args, blocks: int = 7, calls: int = 200) -> float:
    for _ in range(20):
        fn(*args)
    times = []
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(calls):
            fn(*args)
        times.append((time.perf_counter() - t) / calls * 1e3)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", type=Path, default=Path("assets/checkpoints/mug.pt"))
    ap.add_argument("--rows", type=int, nargs="+", default=[3, 96])
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = Flow6DEstimator.from_checkpoint(args.checkpoint).model
    K = model.config.num_bins
    print(f"{args.checkpoint} threads={args.threads}")
    print(f"{'step':<6}{'rows':>6}{'eager ms':>10}{'compiled ms':>13}{'compile s':>11}{'max diff':>11}")
    with torch.inference_mode():
        for rows in args.rows:
            dfm = ConditionedDFM(model.dfm, torch.randn(rows, model.encoder.out_dim), model.sampler.time_grid())
            cfm = ConditionedVelocity(model.velocity, torch.randn(rows, model.cfm_encoder.out_dim), model.ode.grid(),
                                      model.ot_path, model.config.cfm.predict)
            cases = {
                "dfm": (lambda x, i: dfm.step(x, i).float().softmax(-1), (torch.randint(0, K, (rows, 6)), 5)),
                "cfm": (lambda z, i: cfm.step(z, i), (torch.randn(rows, 6), 5)),
            }
            for name, (fn, inputs) in cases.items():
                eager = per_call_ms(fn, *inputs)
                t = time.perf_counter()
                compiled = torch.compile(fn, dynamic=False)
                compiled(*inputs)
                compile_s = time.perf_counter() - t
                fast = per_call_ms(compiled, *inputs)
                diff = (compiled(*inputs) - fn(*inputs)).abs().max().item()
                print(f"{name:<6}{rows:>6}{eager:>10.3f}{fast:>13.3f}{compile_s:>11.1f}{diff:>11.1e}")


if __name__ == "__main__":
    main()
