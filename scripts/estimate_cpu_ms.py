"""Process CPU ms per `Flow6DEstimator.estimate` call (one thread, median of repeats), for
before/after comparisons on a shared machine: run it at two checkouts side by side.

    PYTHONPATH=CHECKOUT python scripts/estimate_cpu_ms.py CHECKOUT MUG_TEST_DIR LAPTOP_TEST_DIR

Prints one line per call (checkpoint, batch size, ms) and a JSON summary (docs/speed.md).
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from sim.dataset import load

# (checkpoint, test set index, ((batch size, repeats), ...))
PLAN = (("mug", 0, ((1, 8), (32, 2))), ("laptop", 1, ((1, 8),)), ("mug-regression", 0, ((1, 8),)))


def main() -> None:
    root, data_dirs = sys.argv[1], (sys.argv[2], sys.argv[3])
    torch.set_num_threads(1)
    sets = [load(d) for d in data_dirs]
    out = {}
    for name, k, plan in PLAN:
        est = Flow6DEstimator.from_checkpoint(f"{root}/assets/checkpoints/{name}.pt")
        for B, reps in plan:
            samples = [sets[k][i] for i in range(B)]
            pts, Tw = [s["points"] for s in samples], np.stack([s["T_world_cam"] for s in samples])
            est.estimate(pts, T_world_cam=Tw)
            ts = []
            for r in range(reps):
                t = time.process_time()
                est.estimate(pts, T_world_cam=Tw, seed=r)
                ts.append((time.process_time() - t) * 1e3)
            out[f"{name} B={B}"] = round(float(np.median(ts)), 1)
            print(name, B, out[f"{name} B={B}"], flush=True)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
