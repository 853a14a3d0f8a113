"""What one tracking refinement does to a prior: `Flow6DEstimator.refine` started from the true
pose, from the cold estimate, and applied again and again with nothing pulling it back.

    python scripts/refine_from_prior.py [--categories can,bottle,mug,box] [--objects 60] [--repeats 10] [--seed 0]

For `--objects` samples of each `data/<category>-test` (every n-th): the mean root rotation
error (deg, under the category's symmetry) and translation error (cm) of the cold estimate
(`estimate`, the checkpoint's pooling and one hypothesis), of one refinement from the true
pose and from the cold estimate at the tracking grid step (`TrackingConfig.start_step` of
`flow_steps`), and of `--repeats` refinements in a row from each, every one from the one before
(what `ObjectTracker` would do with `prior_weight` 0). `--threads` torch threads (default 2).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.geometry import rotation_error
from perception.tracking import TrackingConfig
from tracking_bench import checkpoint_and_test_set  # scripts/, beside this one


def errors(est: Flow6DEstimator, T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """(B, 4, 4) root poses against the truth -> mean rotation error (deg), mean translation error (cm)."""
    rot = np.degrees(rotation_error(torch.from_numpy(np.ascontiguousarray(T[:, :3, :3])),
                                    torch.from_numpy(np.ascontiguousarray(T_gt[:, :3, :3])), est.symmetry).numpy())
    return float(rot.mean()), float(np.linalg.norm(T[:, :3, 3] - T_gt[:, :3, 3], axis=1).mean() * 100)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", default="can,bottle,mug,box")
    ap.add_argument("--checkpoints", type=Path, default=Path("assets/checkpoints"))
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--objects", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrackingConfig()
    print("mean root rotation error (deg) / translation error (cm)")
    print(f"{'category':10s} {'cold H=3':>12s} {'cold H=1':>12s} {'1 from truth':>13s} {'1 from cold':>12s}"
          f" {f'{args.repeats} from truth':>14s} {f'{args.repeats} from cold':>13s}")
    for category in args.categories.split(","):
        est, data = checkpoint_and_test_set(args.checkpoints, args.data, category)
        stride = max(1, len(data) // args.objects)
        samples = [data[i * stride % len(data)] for i in range(args.objects)]
        clouds = [np.asarray(s["points"]) for s in samples]
        Tw = np.stack([np.asarray(s["T_world_cam"]) for s in samples])
        T_gt = np.stack([np.asarray(s["T_cam_part"])[0] for s in samples])

        def refine(T: np.ndarray, seed: int) -> np.ndarray:
            return est.refine(clouds, Tw, T, cfg.start_step, seed=seed, steps=cfg.flow_steps).T_cam_part[:, 0]

        cold = est.estimate(clouds, T_world_cam=Tw, seed=args.seed).T_cam_part[:, 0]
        cold1 = est.estimate(clouds, T_world_cam=Tw, seed=args.seed, hypotheses=1).T_cam_part[:, 0]
        chains = {}
        for name, start in (("truth", T_gt), ("cold", cold)):
            T = start
            for k in range(args.repeats):
                T = refine(T, args.seed + k)
                if k == 0:
                    chains["1 " + name] = T
            chains["n " + name] = T
        cells = [errors(est, T, T_gt) for T in (cold, cold1, chains["1 truth"], chains["1 cold"], chains["n truth"], chains["n cold"])]
        widths = (12, 12, 13, 12, 14, 13)
        print(f"{category:10s} " + " ".join(f"{f'{r:.2f} / {t:.2f}':>{w}s}" for (r, t), w in zip(cells, widths)))


if __name__ == "__main__":
    main()
