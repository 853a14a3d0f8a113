"""The episode loop takes its planner as an argument and runs the plan's phases by kind and role."""
from __future__ import annotations

import dataclasses

from grasping.benchmark import benchmark
from grasping.episode import EpisodeConfig, EpisodeObserver, run_episode
from grasping.feasibility import ArmModel
from grasping.plan_types import PlanFailure
from grasping.planner import GraspPlanner
from grasping.success import SuccessConfig
from grasping.types import Plan, Reason


class RenamingPlanner:
    """The default planner, its phases renamed: the episode must not care what they are called."""

    made: list["RenamingPlanner"] = []

    def __init__(self, category, kinematics, config, success):
        self.args = (category, kinematics, config, success)
        self.inner = GraspPlanner(category, kinematics, config, success)
        self.calls, self.plans = [], []
        RenamingPlanner.made.append(self)

    def __call__(self, observation, estimate, joint=None, exclude=(), start_state=None):
        self.calls.append((observation, estimate, joint, exclude, start_state))
        plan = self.inner(observation, estimate, joint=joint, exclude=exclude, start_state=start_state)
        if not isinstance(plan, PlanFailure):
            phases = tuple(dataclasses.replace(p, name=f"step{k}-{p.kind.value}") for k, p in enumerate(plan.plan.phases))
            plan = dataclasses.replace(plan, plan=Plan(phases, plan.plan.grasp))
        self.plans.append(plan)
        return plan


class NoPlan:
    def __init__(self, category, kinematics, config, success):
        pass

    def __call__(self, observation, estimate, joint=None, exclude=(), start_state=None):
        return PlanFailure(Reason.NO_GRASP, "a stub planner that never plans")


class Seen(EpisodeObserver):
    def __init__(self):
        self.plans, self.phases = [], []

    def on_plan(self, plan):
        self.plans.append(plan)

    def on_phase(self, name, result):
        self.phases.append(name)


def test_the_episode_runs_the_planner_it_is_given():
    RenamingPlanner.made.clear()
    seen = Seen()
    config = EpisodeConfig(success=SuccessConfig(hold_time=1.0))
    result = run_episode("box", 3, "oracle", observer=seen, config=config, planner=RenamingPlanner)
    assert result.success, result.detail
    (planner,) = RenamingPlanner.made
    category, kinematics, planner_config, success = planner.args
    assert category == "box" and isinstance(kinematics, ArmModel)
    assert planner_config is config.planner and success is config.success  # one success rule for both
    assert planner.calls and seen.plans == planner.plans  # the plans the loop ran are the injected planner's
    assert seen.plans[-1].candidates  # carried for the recorder
    # Renamed phases ran by kind and role: the pick's hold window included, held for the configured time.
    n = len(seen.plans[-1].plan.phases)
    assert seen.phases[0] == "step0-open" and seen.phases[-2:] == [f"step{n - 2}-linear", f"step{n - 1}-hold"], seen.phases
    assert result.detail.endswith("for 1 s")


def test_a_planner_failure_ends_the_episode_with_its_reason():
    result = run_episode("can", 0, "oracle", planner=NoPlan)
    assert result.reason is Reason.NO_GRASP and result.detail == "a stub planner that never plans"


def test_the_benchmark_passes_the_planner_through():
    summary = benchmark(["can"], 1, 0, planner=NoPlan)
    assert summary["per_category"]["can"]["failures"] == {"no_reachable_grasp": 1}
