"""Accuracy floors of the shipped checkpoints, checked in CI on freshly generated test data.

    python -m tools.pose_floors measure [--categories mug,box] [--margin 5] [--scene single|hard]

For every checkpoint in `assets/checkpoints/`, generates the CI test set (test split, seed
`CI_SEED`, `CI_SAMPLES` samples; the same every time), evaluates it, and writes
`assets/checkpoints/floors.json`: per checkpoint the measured metrics and floors `margin`
points under them (or above, for errors). `tests/perception/test_shipped_checkpoints.py`
re-measures and fails below a floor, so a change that silently breaks a model cannot land.

`--scene hard` does the same on a hard-world CI set (`sim.sampling.hard_config`, same seed,
`CI_HARD_SAMPLES` samples, objects with `visib_fract` >= `CI_MIN_VISIB` scored) and stores it
under the checkpoint's `"hard"` key; checkpoints without one are not held to the hard world.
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
CI_HARD_SAMPLES = 64
CI_MIN_VISIB = 0.3
SCENES = ("single", "hard")
# Accuracies that must not drop below the floor (percent) and errors that must not rise above it.
ACCURACIES = ("acc_10deg5cm", "acc_5deg2cm")
ERRORS = ("rot_err_deg_median", "trans_err_cm_mean")
# Articulated checkpoints also keep every child part and joint in check: the absolute slack added
# to `margin` percent of each error, in that error's unit.
PART_ERRORS = {"rot_err_deg_mean": 0.5, "trans_err_norm_mean": 0.005}
JOINT_ERRORS = {"state_err_mean": {"rad": 0.02, "m": 0.003}}


def ci_dataset(category: str, out_dir: Path, scene: str = "single") -> Path:
    """Generate (or reuse) the CI test set of `category` and `scene` in `out_dir`; returns its folder."""
    from sim.generate import GenerationConfig, generate
    from sim.sampling import hard_config

    if scene not in SCENES:
        raise ValueError(f"scene must be one of {SCENES}, got {scene!r}.")
    if scene == "single":
        folder = Path(out_dir) / f"{category}-ci"
        config = GenerationConfig(category=category, split="test", num=CI_SAMPLES, seed=CI_SEED, num_instances=24)
    else:
        folder = Path(out_dir) / f"{category}-hard-ci"
        config = hard_config(category, split="test", num=CI_HARD_SAMPLES, seed=CI_SEED, num_instances=24)
    generate(config, folder, cache_dir=Path(out_dir) / "objects")
    return folder


def measure(checkpoint: Path, data_dir: Path, min_visib: float | None = None) -> dict[str, Any]:
    """The evaluation report of `checkpoint` on `data_dir` (seed 0, as `flow6d evaluate`).

    `min_visib` scores only the samples with at least that `visib_fract` (hard-world sets).
    """
    from perception.estimator import Flow6DEstimator
    from perception.evaluate import VisibleSubset, evaluate
    from sim.dataset import load

    estimator = Flow6DEstimator.from_checkpoint(checkpoint)
    kind = "regression" if estimator.model_type == "regression" else "flow6d"
    data = load(data_dir)
    if min_visib is not None:
        data = VisibleSubset(data, min_visib)
    return evaluate(estimator, data, kind=kind, latency_samples=1, seed=0).report


def floors_of(entry: dict[str, Any], scene: str) -> dict[str, float] | None:
    """The floors a `floors.json` entry sets for `scene`, or None when it sets none."""
    if scene == "single":
        return entry["floor"]
    return entry.get("hard", {}).get("floor")


def tracked(report: dict[str, Any]) -> dict[str, tuple[float, str, float]]:
    """Every figure CI holds a checkpoint to: name -> (value, "acc" | "err", absolute slack).

    Names are the metric keys, plus `parts.<name>.<key>` and `joints.<name>.<key>` for the child
    parts and joints of articulated categories (the root part is the top-level metrics).
    """
    m = report["metrics"]
    out = {k: (float(m[k]), "acc", 0.0) for k in ACCURACIES}
    out.update({k: (float(m[k]), "err", 0.5) for k in ERRORS})
    for part in report.get("parts", [])[1:]:
        out.update({f"parts.{part['name']}.{k}": (float(part[k]), "err", slack) for k, slack in PART_ERRORS.items()})
    for joint in report.get("joints", []):
        out.update({f"joints.{joint['name']}.{k}": (float(joint[k]), "err", slack[joint["state_unit"]])
                    for k, slack in JOINT_ERRORS.items()})
    return out


def floors_from(report: dict[str, Any], margin: float) -> dict[str, float]:
    """`margin` points under each accuracy; `margin` percent plus the slack over each error."""
    floors = {}
    for key, (value, kind, slack) in tracked(report).items():
        floors[key] = max(0.0, round(value - margin, 2)) if kind == "acc" else round(value * (1 + margin / 100) + slack, 4)
    return floors


def violations(report: dict[str, Any], floors: dict[str, float]) -> list[str]:
    """Human-readable list of the figures in `report` that miss their floor (missing ones included)."""
    out = []
    figures = tracked(report)
    for key, floor in floors.items():
        if key not in figures:
            out.append(f"{key}: not in the report")
            continue
        value, kind, _ = figures[key]
        if kind == "acc" and value < floor:
            out.append(f"{key} {value:.2f} < floor {floor}")
        elif kind == "err" and value > floor:
            out.append(f"{key} {value:.4f} > floor {floor}")
    return out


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
    ap.add_argument("--scene", choices=SCENES, default="single",
                    help="the CI set to measure on: single (the entry's floors) or hard (its 'hard' floors)")
    args = ap.parse_args(argv)
    wanted = set(filter(None, args.categories.split(",")))
    floors = json.loads(FLOORS_FILE.read_text()) if FLOORS_FILE.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for ckpt in shipped_checkpoints():
            category = category_of(ckpt)
            if wanted and category not in wanted:
                continue
            hard = args.scene == "hard"
            report = measure(ckpt, ci_dataset(category, Path(tmp), args.scene), CI_MIN_VISIB if hard else None)
            entry = {"measured": {k: v for k, (v, _, _) in tracked(report).items()},
                     "floor": floors_from(report, args.margin), "ci_seed": CI_SEED}
            if hard:
                if ckpt.name not in floors:
                    raise SystemExit(f"{ckpt.name} has no single-scene floors yet; measure those first.")
                entry.update(ci_samples=CI_HARD_SAMPLES, min_visib=CI_MIN_VISIB, scored=report["num_samples"])
                floors[ckpt.name]["hard"] = entry
            else:
                entry["ci_samples"] = CI_SAMPLES
                if "hard" in floors.get(ckpt.name, {}):
                    entry["hard"] = floors[ckpt.name]["hard"]
                floors[ckpt.name] = entry
            print(ckpt.name, args.scene, json.dumps(entry))
    FLOORS_FILE.write_text(json.dumps(floors, indent=2, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
