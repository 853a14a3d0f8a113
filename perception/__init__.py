"""Flow6D: category-level 6D pose (and articulation) estimation from a depth point cloud.

Public API:
    Flow6DEstimator, PoseEstimate, EstimateDiagnostics   (perception.estimator)
    Flow6DConfig, RegressionConfig, TrainConfig and their parts   (perception.config)
    KinematicTree, JointHead              (perception.joints: articulated categories)
    train                                 (perception.train)
    evaluate, write_json, write_predictions, format_table, plot_error_cdfs   (perception.evaluate)
    checkpoint.load / checkpoint.save     (perception.checkpoint)
Submodules are imported lazily so `import perception` stays cheap.
"""
from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Flow6DEstimator": "perception.estimator",
    "PoseEstimate": "perception.estimator",
    "EstimateTrace": "perception.estimator",
    "EstimateDiagnostics": "perception.estimator",
    "Flow6DConfig": "perception.config",
    "RegressionConfig": "perception.config",
    "TrainConfig": "perception.config",
    "EncoderConfig": "perception.config",
    "BinConfig": "perception.config",
    "DFMConfig": "perception.config",
    "CFMConfig": "perception.config",
    "JointConfig": "perception.config",
    "KinematicTree": "perception.joints",
    "JointHead": "perception.joints",
    "Flow6D": "perception.model",
    "RegressionModel": "perception.regression",
    "train": "perception.train",
    "evaluate": "perception.evaluate",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'perception' has no attribute {name!r}")
