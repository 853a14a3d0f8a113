"""Where `perception/neighbours.py` and the library calls it replaced disagree, on a dataset.

    python scripts/grouping_diff.py --checkpoint assets/checkpoints/scissors.pt --data DIR [--seed 0]

Every cloud of DIR is cleaned and resampled as the checkpoint's encoder config says (one
resampling per cloud, seeded), then its isolation distances and SA1 neighbourhoods are computed
both ways: by the loops, and by `torch.cdist` + `topk` as before (`cdist`'s default matrix-product
form for the isolation distances, its exact form for the kNN). Prints how many clouds had some
keep-or-drop decision differ, the largest isolation-distance difference, and how many had some
SA1 neighbour set with other indices, and with other coordinates.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from perception.estimator import Flow6DEstimator
from perception.processor import OUTLIER_NEIGHBOURS, OUTLIER_REFERENCE, above_support, compute_grouping, isolation, resample
from sim.dataset import load


def library_isolation(points: np.ndarray) -> np.ndarray:
    p = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))
    d = torch.cdist(p, p[:OUTLIER_REFERENCE])
    return d.topk(OUTLIER_NEIGHBOURS, dim=-1, largest=False).values[:, OUTLIER_NEIGHBOURS - 1].numpy()


def library_knn(query: np.ndarray, ref: np.ndarray, k: int) -> np.ndarray:
    d = torch.cdist(torch.from_numpy(query), torch.from_numpy(ref), compute_mode="donot_use_mm_for_euclid_dist")
    return d.topk(k, dim=-1, largest=False).indices.numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = Flow6DEstimator.from_checkpoint(args.checkpoint).config.encoder
    data = load(args.data)
    rng = np.random.default_rng(args.seed)
    decisions = index_sets = coordinate_sets = 0
    largest = 0.0
    for i in range(len(data)):
        s = data[i]
        p = np.asarray(s["points"], dtype=np.float64)
        if cfg.support_margin > 0:
            p = above_support(p, np.asarray(s["T_world_cam"], dtype=np.float64), cfg.support_margin)
        p = resample(p, cfg.num_points, rng)
        a, b = library_isolation(p), isolation(p)
        largest = max(largest, float(np.abs(a - b).max()))
        factor = cfg.outlier_factor or 4.0
        decisions += bool(((a <= factor * np.median(a)) != (b <= factor * np.median(b))).any())
        pw = (p - p.mean(0)).astype(np.float32)
        g = compute_grouping(pw, cfg)
        old = library_knn(pw[g.idx1], pw, cfg.sa1_neighbors)
        index_sets += any(set(x) != set(y) for x, y in zip(old, g.nbr1))
        coordinate_sets += any(not np.array_equal(np.sort(pw[x], axis=0), np.sort(pw[y], axis=0)) for x, y in zip(old, g.nbr1))
    print(f"{len(data)} clouds ({cfg.num_points} points each): isolation decisions differ in {decisions}, "
          f"largest isolation-distance difference {largest:.2g} m; SA1 neighbour sets with other indices in "
          f"{index_sets}, with other coordinates in {coordinate_sets}")


if __name__ == "__main__":
    main()
