"""Accuracy floors of the shipped checkpoints, checked in CI on freshly generated test data.

    python -m perception.shipped measure [--categories mug,box] [--margin 5]

For every checkpoint in `assets/checkpoints/`, generates the CI test set (test split, seed
`CI_SEED`, `CI_SAMPLES` samples; the same every time), evaluates it, and writes
`assets/checkpoints/floors.json`: per checkpoint the measured metrics and floors `margin`
points under them (or above, for errors). `tests/perception/test_shipped_checkpoints.py`
re-measures and fails below a floor, so a change that silently breaks a model cannot land.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from assets import CHECKPOINT_DIR

FLOORS_FILE = CHECKPOINT_DIR / "floors.json"
CI_SEED = 7
CI_SAMPLES = 48
# Accuracies that must not drop below the floor (percent) and errors that must not rise above it.
ACCURACIES = ("acc_10deg5cm", "acc_5deg2cm")
ERRORS = ("rot_err_deg_median", "trans_err_cm_mean")


def ci_dataset(category: str, out_dir: Path) -> Path:
    """Generate (or reuse) the CI test set of `category` in `out_dir`; returns its folder."""
    from sim.generate import GenerationConfig, generate

    folder = Path(out_dir) / f"{category}-ci"
    config = GenerationConfig(category=category, split="test", num=CI_SAMPLES, seed=CI_SEED, num_instances=24)
    generate(config, folder, cache_dir=Path(out_dir) / "objects")
    return folder


def measure(checkpoint: Path, data_dir: Path) -> dict[str, Any]:
    """The evaluation report of `checkpoint` on `data_dir` (seed 0, as `flow6d evaluate`)."""
    from perception.estimator import Flow6DEstimator
    from perception.evaluate import evaluate
    from sim.dataset import load

    estimator = Flow6DEstimator.from_checkpoint(checkpoint)
    kind = "regression" if estimator.model_type == "regression" else "flow6d"
    return evaluate(estimator, load(data_dir), kind=kind, latency_samples=1, seed=0).report


def floors_from(report: dict[str, Any], margin: float) -> dict[str, float]:
    m = report["metrics"]
    floors = {k: max(0.0, round(m[k] - margin, 2)) for k in ACCURACIES}
    floors.update({k: round(m[k] * (1 + margin / 100) + margin / 10, 2) for k in ERRORS})
    return floors


def shipped_checkpoints() -> list[Path]:
    return sorted(CHECKPOINT_DIR.glob("*.pt"))


def category_of(checkpoint: Path) -> str:
    return checkpoint.stem.removesuffix("-regression")


def main(argv: list[str] | None = None) -> None:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("measure",))
    ap.add_argument("--categories", default="", help="comma-separated subset (default: every shipped checkpoint)")
    ap.add_argument("--margin", type=float, default=5.0, help="points under the measured accuracy (default: 5)")
    args = ap.parse_args(argv)
    wanted = set(filter(None, args.categories.split(",")))
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for ckpt in shipped_checkpoints():
            category = category_of(ckpt)
            if wanted and category not in wanted:
                continue
            report = measure(ckpt, ci_dataset(category, Path(tmp)))
            floors[ckpt.name] = {"measured": {k: report["metrics"][k] for k in ACCURACIES + ERRORS},
                                 "floor": floors_from(report, args.margin),
                                 "ci_seed": CI_SEED, "ci_samples": CI_SAMPLES}
            print(ckpt.name, json.dumps(floors[ckpt.name]))
    FLOORS_FILE.write_text(json.dumps(floors, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
