"""IK success and time on reachable poses.

    python -m tools.ik_bench [--targets N] [--batch B] [--seed S]

Targets are FK of uniform in-limit configurations, so each has at least one exact solution.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from grasping.ik import PandaIK
from grasping.robot import HOME_Q


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tools.ik_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=500)
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    ik = PandaIK()
    rng = np.random.default_rng(args.seed)
    targets = ik.fk(ik.sample_configurations(rng, args.targets))
    ok, pos, rot, times = [], [], [], []
    for start in range(0, args.targets, args.batch):
        t0 = time.perf_counter()
        res = ik.solve(targets[start:start + args.batch], q_seed=np.array(HOME_Q), rng=rng)
        times.append(time.perf_counter() - t0)
        ok.append(res.success)
        pos.append(res.pos_err[res.success])
        rot.append(res.rot_err_deg[res.success])
    ok_all, pos_all, rot_all = np.concatenate(ok), np.concatenate(pos), np.concatenate(rot)
    print(f"targets {args.targets}, batch {args.batch}, restarts {ik.config.num_restarts} + seed, "
          f"torch threads {torch.get_num_threads()}")
    print(f"success {100 * ok_all.mean():.1f}%  max pos err {pos_all.max() * 1000:.3f} mm  "
          f"max rot err {rot_all.max():.3f} deg")
    print(f"time per batch {np.mean(times) * 1000:.0f} ms (median {np.median(times) * 1000:.0f}), "
          f"per target {np.sum(times) / args.targets * 1000:.1f} ms")


if __name__ == "__main__":
    main()
