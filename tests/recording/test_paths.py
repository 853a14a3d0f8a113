"""Entity paths are constants in one place, and nothing outside `recording/` imports rerun."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from recording import paths

REPO = Path(__file__).resolve().parents[2]


def _constants() -> dict[str, str]:
    skip = {"TIMELINES", "POSE_DIMS"}
    return {k: v for k, v in vars(paths).items() if k.isupper() and isinstance(v, str) and k not in skip}


def test_paths_are_unique_and_relative():
    # Timeline names live in their own namespace: "episode" is both a timeline and a path.
    values = [v for v in _constants().values() if v not in paths.TIMELINES]
    assert len(values) == len(set(values))
    for v in values:
        assert v and not v.startswith("/") and not v.endswith("/") and " " not in v, v


def test_spatial_entities_share_the_world_root():
    for name in ("TABLE", "ROBOT", "POINTS", "GT_BOXES", "EST_BOXES", "GT_JOINTS", "EST_JOINTS",
                 "GRASP_CANDIDATES", "GRASP_CHOSEN", "GRASP_REJECTED", "PLAN_PATH", "CAMERA", "CAMERA_DEPTH"):
        assert getattr(paths, name).startswith(paths.WORLD + "/"), name
    assert paths.CAMERA_DEPTH.startswith(paths.CAMERA + "/")
    assert paths.CAMERA_SEGMENTATION.startswith(paths.CAMERA + "/")


def test_builders():
    assert paths.object_part(2) == "world/object/parts/2"
    assert paths.robot_link("panda_link3") == "world/robot/panda_link3"
    assert paths.dfm_dim("rz") == "estimator/dfm/rz"
    assert paths.dfm_truth("rz") == "estimator/dfm/rz/truth"
    assert paths.timing("cfm") == "timings/cfm"
    assert paths.benchmark_success_rate("mug") == "benchmark/mug/success_rate"
    assert len(paths.POSE_DIMS) == 6
    for bad in ("", "a/b", " x"):
        with pytest.raises(ValueError, match="Got"):
            paths.timing(bad)


def test_only_recording_imports_rerun():
    pattern = re.compile(r"^\s*(import rerun|from rerun)", re.MULTILINE)
    offenders = []
    for package in ("sim", "perception", "grasping", "flow6d_cli"):
        for source in (REPO / package).rglob("*.py"):
            if pattern.search(source.read_text(encoding="utf-8", errors="replace")):
                offenders.append(str(source.relative_to(REPO)))
    assert offenders == [], f"only recording/ may import rerun: {offenders}"
