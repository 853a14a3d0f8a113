"""Regenerate tests/perception/data/golden_estimates.npz: shipped-checkpoint estimates on fixed
synthetic clouds and seeds, which tests/perception/test_speed.py holds the estimator to (1e-5).

    PYTHONPATH=. python scripts/golden_estimates.py

Run it only on purpose: when a change is meant to alter the numbers the estimator computes.
The file was first written by the estimator before the speed work (commit b8882b6).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from perception.estimator import Flow6DEstimator, PoseEstimate
from perception.synthetic import make_laptop_samples, make_samples

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "perception" / "data" / "golden_estimates.npz"
CHECKPOINTS = ("mug", "mug-regression", "laptop")
FIELDS = ("R", "t", "extents", "joint_axis", "joint_origin", "joint_state", "top_bins", "top_probs", "anchor_bins")
DIAGNOSTIC_FIELDS = ("top_bins", "top_probs", "anchor_bins")


def field_of(pose: PoseEstimate, name: str) -> np.ndarray | None:
    """One of FIELDS from an estimate (the bins live in its diagnostics)."""
    if name in DIAGNOSTIC_FIELDS:
        return None if pose.diagnostics is None else getattr(pose.diagnostics, name)
    return getattr(pose, name)


def golden_clouds(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(4, N, 3) clouds and (4, 4, 4) camera poses for checkpoint `name` (seeded, no simulator)."""
    if name.startswith("laptop"):
        samples = make_laptop_samples(4, seed=3, num_points=1024)
    else:
        samples = make_samples(4, seed=3, category="mug", num_points=1024)
    return np.stack([s["points"] for s in samples]), np.stack([s["T_world_cam"] for s in samples])


def golden_runs(est: Flow6DEstimator, clouds: np.ndarray, Tw: np.ndarray) -> dict[str, dict]:
    """The calls the golden file records: a batch of 4 at the default pooling, one cloud at H = 1 and H = 5."""
    return {
        "batch": dict(points=clouds, T_world_cam=Tw, seed=11),
        "single_h1": dict(points=clouds[1], T_world_cam=Tw[1], seed=5, hypotheses=1),
        "single_h5": dict(points=clouds[2], T_world_cam=Tw[2], seed=6, hypotheses=5),
    }


def main() -> None:
    torch.set_num_threads(1)
    out: dict[str, np.ndarray] = {}
    for name in CHECKPOINTS:
        est = Flow6DEstimator.from_checkpoint(ROOT / "assets" / "checkpoints" / f"{name}.pt")
        clouds, Tw = golden_clouds(name)
        for run, kwargs in golden_runs(est, clouds, Tw).items():
            pose = est.estimate(**kwargs)
            for f in FIELDS:
                v = field_of(pose, f)
                if v is not None:
                    out[f"{name}/{run}/{f}"] = np.asarray(v)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **out)
    print(f"wrote {len(out)} arrays to {OUT}")


if __name__ == "__main__":
    main()
