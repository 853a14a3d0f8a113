"""Could a rule pick the right one among an object's independent estimates? (docs/hard-world.md,
"The per-part means move with the seed").

    python scripts/hypothesis_selection.py --category scissors [--runs 8] [--data data/scissors-hard-test]

Scores the hard split as `flow6d evaluate --min-visib 0.3` does, `--runs` times with one
hypothesis per cloud (run k draws from seed 1000 k + the batch's start), then per object keeps
one of the runs by each rule below and prints every part's mean rotation error:

- each run alone, and the checkpoint's own pooling (its default hypotheses, evaluation seed 0);
- closest fit: the run whose estimated part boxes leave the cloud's points nearest (the mean
  distance from each point to the nearest box, 0 inside one);
- most inside: the run whose part boxes hold the most points;
- best of the runs: the one with the least summed part error, known only to the scorer (how
  much any selection rule could gain).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from perception.estimator import Flow6DEstimator, PoseEstimate
from perception.evaluate import VisibleSubset
from perception.metrics import rotation_errors_deg
from perception.processor import symmetry_order
from sim.dataset import load

BATCH = 64  # as `perception.evaluate.evaluate` batches, so run seeds follow the same rule


def distance_outside_boxes(points: np.ndarray, pose: PoseEstimate, row: int) -> np.ndarray:
    """(N, 3) camera-frame points -> (N,) distance to the nearest of row `row`'s part boxes (0 inside)."""
    best = np.full(len(points), np.inf)
    for k in range(pose.R.shape[1]):
        local = (points - pose.t[row, k]) @ pose.R[row, k]
        best = np.minimum(best, np.linalg.norm(np.maximum(np.abs(local) - pose.extents[row, k] / 2, 0.0), axis=1))
    return best


def part_errors(pose: PoseEstimate, T_gt: np.ndarray, sym_root: np.ndarray) -> np.ndarray:
    """(B, P) rotation errors in degrees, the root scored with its symmetry."""
    P = T_gt.shape[1]
    return np.stack([rotation_errors_deg(pose.R[:, p], T_gt[:, p, :3, :3], sym_root if p == 0 else np.ones(len(T_gt), int))
                     for p in range(P)], 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--category", required=True)
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: assets/checkpoints/CATEGORY.pt")
    ap.add_argument("--data", type=Path, default=None, help="default: data/CATEGORY-hard-test")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--min-visib", type=float, default=0.3)
    args = ap.parse_args()
    if args.runs < 1:
        raise SystemExit("hypothesis_selection: --runs must be at least 1.")
    torch.set_num_threads(1)
    ckpt = args.checkpoint or Path("assets/checkpoints") / f"{args.category}.pt"
    data_dir = args.data or Path("data") / f"{args.category}-hard-test"
    if not (data_dir / "manifest.json").is_file():
        raise SystemExit(f"hypothesis_selection: no dataset at {data_dir} (scripts/generate_hard_data.sh {args.category} 0 400).")
    if not ckpt.is_file():
        raise SystemExit(f"hypothesis_selection: no checkpoint at {ckpt}.")
    est = Flow6DEstimator.from_checkpoint(ckpt)
    samples = VisibleSubset(load(data_dir), args.min_visib)
    M = len(samples)
    clouds = [np.asarray(samples[i]["points"], dtype=np.float64) for i in range(M)]
    Tw = np.stack([np.asarray(samples[i]["T_world_cam"]) for i in range(M)])
    T_gt = np.stack([np.asarray(samples[i]["T_cam_part"], dtype=np.float64) for i in range(M)])
    sym = np.array([symmetry_order(str(samples[i]["category"]), bool(samples[i].get("handle_visible", True)))
                    for i in range(M)])
    P = T_gt.shape[1]
    K = args.runs
    err = np.zeros((K, M, P))
    outside = np.zeros((K, M))
    inside = np.zeros((K, M))
    pooled = np.zeros((M, P))
    for b0 in range(0, M, BATCH):
        rows = slice(b0, min(M, b0 + BATCH))
        pose = est.estimate(clouds[rows], T_world_cam=Tw[rows], seed=b0)
        pooled[rows] = part_errors(pose, T_gt[rows], sym[rows])
        for k in range(K):
            pose = est.estimate(clouds[rows], T_world_cam=Tw[rows], seed=1000 * k + b0, hypotheses=1)
            err[k, rows] = part_errors(pose, T_gt[rows], sym[rows])
            for j, i in enumerate(range(rows.start, rows.stop)):
                d = distance_outside_boxes(clouds[i], pose, j)
                outside[k, i], inside[k, i] = d.mean(), (d == 0).mean()
    names = [str(p) for p in range(P)]
    print(f"{data_dir}: {M} objects with visib_fract >= {args.min_visib}; per-part rotation means (deg), parts {', '.join(names)}")

    def show(label: str, e: np.ndarray) -> None:
        print(f"  {label:<44s}" + "".join(f"{v:8.2f}" for v in e.mean(0)))

    show(f"pooled, {est.config.hypotheses.num} hypotheses (evaluate's seed 0)", pooled)
    for k in range(K):
        show(f"run {k} alone (one hypothesis)", err[k])
    each = np.arange(M)
    for n in sorted({min(3, K), K}):
        show(f"closest fit of the first {n}", err[outside[:n].argmin(0), each])
        show(f"most inside of the first {n}", err[inside[:n].argmax(0), each])
        show(f"best of the first {n} (known to the scorer only)", err[err[:n].sum(2).argmin(0), each])


if __name__ == "__main__":
    main()
