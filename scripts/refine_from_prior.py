"""What one tracking refinement does to a prior, in each of `perception.tracking`'s modes:
`tracking.refine` started from the true pose, from the true pose perturbed, from the cold
estimate, and applied again and again with nothing pulling it back.

    python scripts/refine_from_prior.py [--categories can,bottle,mug,box] [--objects 60] [--repeats 10] [--perturb-deg 1 --perturb-mm 1]

For `--objects` samples of each `data/<category>-test` (every n-th): the mean root rotation
error (deg, under the category's symmetry) and translation error (cm) of the cold estimate
(`estimate`, the checkpoint's pooling) and, per mode (`TrackingConfig`'s defaults otherwise), of
one refinement from the true pose, from the true pose turned by `--perturb-deg` about a random
axis and moved by `--perturb-mm` in a random direction, and from the cold estimate, and of
`--repeats` refinements in a row from the cold estimate, every one from the one before (what
`ObjectTracker` would do with `prior_weight` 0). `--threads` torch threads (default 2).
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.geometry import rotation_error
from perception.tracking import TrackingConfig, refine
from sim.geometry import axis_angle_to_matrix
from sim.seeding import make_rng
from tracking_bench import checkpoint_and_test_set  # scripts/, beside this one


def errors(est: Flow6DEstimator, T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """(B, 4, 4) root poses against the truth -> mean rotation error (deg), mean translation error (cm)."""
    rot = np.degrees(rotation_error(torch.from_numpy(np.ascontiguousarray(T[:, :3, :3])),
                                    torch.from_numpy(np.ascontiguousarray(T_gt[:, :3, :3])), est.symmetry).numpy())
    return float(rot.mean()), float(np.linalg.norm(T[:, :3, 3] - T_gt[:, :3, 3], axis=1).mean() * 100)


def perturbed(T: np.ndarray, deg: float, mm: float, rng: np.random.Generator) -> np.ndarray:
    """(B, 4, 4) poses each turned by `deg` about a random axis (camera frame) and moved by `mm`."""
    out = np.array(T, dtype=np.float64)
    for b in range(len(out)):
        out[b, :3, :3] = axis_angle_to_matrix(rng.normal(size=3), np.radians(deg)) @ out[b, :3, :3]
        d = rng.normal(size=3)
        out[b, :3, 3] += d / np.linalg.norm(d) * mm / 1000
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", default="can,bottle,mug,box")
    ap.add_argument("--modes", default="late,anchor")
    ap.add_argument("--checkpoints", type=Path, default=Path("assets/checkpoints"))
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--objects", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--perturb-deg", type=float, default=1.0)
    ap.add_argument("--perturb-mm", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    modes = args.modes.split(",")
    if not set(modes) <= {"late", "anchor"}:
        raise SystemExit(f"error: --modes are late and anchor. Got {args.modes}.")
    print("mean root rotation error (deg) / translation error (cm)")
    head = ("cold", "1 from truth", f"1 from {args.perturb_deg:g} deg {args.perturb_mm:g} mm", "1 from cold",
            f"{args.repeats} from cold")
    print(f"{'category':10s} {'mode':7s} " + " ".join(f"{h:>18s}" for h in head))
    for category in args.categories.split(","):
        est, data = checkpoint_and_test_set(args.checkpoints, args.data, category)
        stride = max(1, len(data) // args.objects)
        samples = [data[i * stride % len(data)] for i in range(args.objects)]
        clouds = [np.asarray(s["points"]) for s in samples]
        Tw = np.stack([np.asarray(s["T_world_cam"]) for s in samples])
        T_gt = np.stack([np.asarray(s["T_cam_part"])[0] for s in samples])
        cold = est.estimate(clouds, T_world_cam=Tw, seed=args.seed).T_cam_part[:, 0]
        near = perturbed(T_gt, args.perturb_deg, args.perturb_mm, make_rng("refine-from-prior", category, args.seed))
        for mode in modes:
            config = dataclasses.replace(TrackingConfig(), mode=mode)

            def once(T: np.ndarray, seed: int) -> np.ndarray:
                return refine(est, clouds, Tw, T, config, seed).T_cam_part[:, 0]

            chain = cold
            for k in range(args.repeats):
                chain = once(chain, args.seed + k + 1)
            cells = [errors(est, T, T_gt) for T in (cold, once(T_gt, args.seed + 1), once(near, args.seed + 1),
                                                     once(cold, args.seed + 1), chain)]
            print(f"{category:10s} {mode:7s} " + " ".join(f"{f'{r:.2f} / {t:.2f}':>18s}" for r, t in cells), flush=True)


if __name__ == "__main__":
    main()
