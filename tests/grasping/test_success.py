"""The success rule has one home: the planner's opening goals and the episode's check agree."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grasping.episode import EpisodeConfig
from grasping.plan_types import PlannerConfig
from grasping.planner import GraspPlanner
from grasping.success import SuccessConfig, held, open_goal, opened, required_opening

# (category, joint type, state the episode found the joint in, upper limit)
RANGES = [("laptop", "revolute", 0.0, 2.0), ("laptop", "revolute", 0.4, 2.0), ("dishwasher", "revolute", 0.0, 1.4),
          ("dishwasher", "revolute", 0.6, 1.4), ("drawer", "prismatic", 0.0, 0.16), ("drawer", "prismatic", 0.03, 0.16)]
RULES = [SuccessConfig(), SuccessConfig(open_fraction=0.7, min_open_revolute=0.3, min_open_prismatic=0.05)]


def test_thresholds_live_in_one_config():
    names = {f.name for f in dataclasses.fields(SuccessConfig)}
    assert {"pick_height", "hold_time", "min_open_revolute", "min_open_prismatic", "max_tilt_deg"} <= names
    for config in (PlannerConfig, EpisodeConfig):
        assert not names & {f.name for f in dataclasses.fields(config)}, config
    assert isinstance(EpisodeConfig().success, SuccessConfig)


@pytest.mark.parametrize("success", RULES)
@pytest.mark.parametrize("category, joint_type, start, upper", RANGES)
def test_planner_goals_pass_the_episode_check(category, joint_type, start, upper, success):
    planner = GraspPlanner(category, None, PlannerConfig(), success)
    spec = planner.spec.joints[0]
    assert (spec.type, spec.upper) == (joint_type, upper)
    threshold = start + required_opening(joint_type, upper - start, success)
    estimate = _estimate(joint_type, state=start + 0.05)  # a regrasp: the part has moved on since
    enough = planner.sufficient_state(estimate, 0, start_state=start)
    target = planner.target_state(estimate, 0, start_state=start)
    # Both goals pass the episode's check (counted from where the episode began), the target
    # by more; and the check fails just short of the threshold the goals count from.
    assert opened(joint_type, start, enough, upper, success) and opened(joint_type, start, target, upper, success)
    assert threshold < enough <= target < upper
    assert not opened(joint_type, start, threshold - 1e-9, upper, success)
    # The planner's goal is the threshold plus its margin, nothing else.
    margin = PlannerConfig().min_margin_revolute if joint_type == "revolute" else PlannerConfig().min_margin_prismatic
    assert enough == pytest.approx(threshold + margin)


def test_the_need_stops_short_of_the_limit():
    # 20 deg left before the stop: 30 deg could never be reached, 98 % of the rest is asked for.
    cfg = SuccessConfig()
    assert required_opening("revolute", np.radians(20.0), cfg) == pytest.approx(0.98 * np.radians(20.0))
    assert required_opening("revolute", 2.0, cfg) == pytest.approx(1.0)
    assert required_opening("prismatic", 0.16, cfg) == pytest.approx(0.10)
    # The planner never aims past its limit margin, even where the threshold lies beyond it.
    assert open_goal("revolute", 1.3, 1.4, 0.15, cfg) == pytest.approx(1.4 - 0.03)
    assert held(0.10, cfg) and not held(0.099, cfg)


def _estimate(joint_type: str, state: float):
    from grasping.estimators import ObjectEstimate

    return ObjectEstimate(T_world_part=np.tile(np.eye(4), (2, 1, 1)), extents=np.full((2, 3), 0.1),
                          joint_type=(joint_type,), joint_axis=np.array([[0.0, 1.0, 0.0]]),
                          joint_origin=np.zeros((1, 3)), joint_state=np.array([state]))
