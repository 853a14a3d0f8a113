"""Grasp planning from a pose estimate: the category rule proposes, clearance and reach filter, a ranking chooses.

The planner is a callable `(observation, estimate) -> GraspPlan | PlanFailure`. It never reads the
simulator: everything comes from the estimate (part poses, box sizes, joints, world frame), the
observed points and a kinematics model of the arm. Its parts:
- `grasping.rules`: the per-category grasp rules, a registry `{category: rule}`;
- `grasping.gripper`: the hand's geometry, to drop candidates in the table or in observed points;
- `grasping.feasibility`: IK of the approach, lift and opening motion, the arm's clearance from
  the table and from the observed points of everything else (`grasping.obstacles`);
- `grasping.success`: the success rule that the opening goals are counted from.
See docs/planner.md.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np

from grasping.actuation import actuation_waypoints
from grasping.estimators import ObjectEstimate
from grasping.control import Controller
from grasping.feasibility import ArmModel, Clutter, Kinematics, check_arc, check_lift, check_reach, reachable_grasps
from grasping.gripper import finger_collisions, flipped, hand_hits, lowest_finger_z
from grasping.observation import Observation
from grasping.plan_types import Candidate, GraspPlan, PlanFailure, PlannerConfig
from grasping.rules import RuleContext, rule_for
from grasping.success import SuccessConfig, open_goal
from grasping.types import Grasp, Phase, PhaseKind, PhaseRole, Plan, Reason
from sim.categories import get_category
from sim.geometry import invert_transform

FLAT_LABELS = ("blade",)  # pinched with the fingertips brushing the table
PUSH_LABELS = ("lift", "press")  # the part is pushed by the closed fingers, not grasped
STAGED = ("drawer", "dishwasher")  # tall fronts: reach the pre-grasp by a straight line from further back
# Open tasks whose grasp may turn relative to the part about an axis parallel to the hinge.
SLIDING_GRASP = ("dishwasher", "laptop")


class Planner(Protocol):
    """What the episode loop calls (`grasping.episode.run_episode(planner=...)` takes a factory
    `(category, kinematics, config, success) -> Planner`, e.g. the class `GraspPlanner`)."""

    def __call__(self, observation: Observation, estimate: ObjectEstimate, joint: int | None = None,
                 exclude: tuple[str, ...] = (), start_state: float | None = None) -> GraspPlan | PlanFailure: ...


PlannerFactory = Callable[[str, Kinematics, PlannerConfig, SuccessConfig], Planner]


class GraspPlanner:
    """Plans a grasp (and the lift or the joint motion) for one category.

    Args:
        category: the object category (its task and rule); a one-line ValueError if it has no rule.
        kinematics: the arm (`grasping.feasibility.ArmModel`; a `Controller` stands for the model it
            moves); only the reachability checks and the side and rim rules use it.
        config: distances and limits.
        success: the success rule the opening goals count from and the hold lasts for.
    """

    def __init__(self, category: str, kinematics: Kinematics | None, config: PlannerConfig | None = None,
                 success: SuccessConfig | None = None):
        self.spec = get_category(category)
        self.category = category
        self.rule = rule_for(category)
        if isinstance(kinematics, Controller):
            kinematics = ArmModel.of_controller(kinematics)
        self.kinematics = kinematics
        self.config = config if config is not None else PlannerConfig()
        self.success = success if success is not None else SuccessConfig()

    # Public ---------------------------------------------------------------------------------

    def __call__(self, observation: Observation, estimate: ObjectEstimate, joint: int | None = None,
                 exclude: tuple[str, ...] = (), start_state: float | None = None) -> GraspPlan | PlanFailure:
        """A checked plan for the object as estimated, or why there is none.

        Args:
            observation: gives the object's points (clearance checks, handle location) and the
                obstacle points of everything else that every motion must miss.
            estimate: the object's estimate in the world frame.
            joint: open tasks: which joint to open (default: the first).
            exclude: labels of candidates that already failed in this episode.
            start_state: open tasks: the joint's state when the episode began (a regrasp continues
                an opening: the goal still counts from there).
        """
        points = observation.points_world()
        if self.spec.task == "open":
            joint = 0 if joint is None else int(joint)
            if len(estimate.joint_type) <= joint:
                return PlanFailure(Reason.ESTIMATOR_ERROR, f"estimate has {len(estimate.joint_type)} joints; "
                                                           f"the task needs joint {joint}")
        clutter = Clutter(observation.obstacles, points)
        every = self.candidates(estimate, points, joint, clutter.others)
        candidates = [c for c in every if c.label not in exclude]
        if not candidates:
            return PlanFailure(Reason.NO_GRASP, f"no {self.category} grasp candidate passes the clearance checks",
                               tuple(every))
        chosen = self._choose(candidates, estimate, joint, start_state, clutter)
        return dataclasses.replace(chosen, candidates=tuple(every))

    def candidates(self, estimate: ObjectEstimate, points: np.ndarray, joint: int | None = None,
                   obstacles: np.ndarray | None = None) -> list[Candidate]:
        """The rule's candidates for this estimate, filtered by table and finger clearance, best first.

        Args:
            estimate: the object in the world frame. points: (N, 3) its observed world points.
            joint: open tasks: the joint to open.
            obstacles: (M, 3) observed points of everything else: the hand's approach corridor
                (the open hand swept back by the pre-grasp distance) must miss them.
        """
        cfg = self.config
        base = self.kinematics.T_world_base if self.kinematics is not None else np.eye(4)
        raw = self.rule(estimate, points, RuleContext(cfg, base, joint if self.spec.task == "open" else None))
        out = []
        for c in raw:
            if c.width > cfg.max_width + 1e-9:
                continue
            clearance = cfg.flat_clearance if c.label.startswith(FLAT_LABELS) else cfg.table_clearance
            if lowest_finger_z(c.T_world_tcp, c.width) < clearance - 1e-6:
                continue
            if finger_collisions(c.T_world_tcp, c.width, points, cfg.pregrasp_distance) > 2:
                continue
            if obstacles is not None and hand_hits(c.T_world_tcp, c.width, obstacles, cfg.pregrasp_distance,
                                                   cfg.obstacle_margin, between=True) > cfg.obstacle_tolerance:
                continue
            out.append(c)
        return sorted(out, key=lambda c: -c.score)

    def target_state(self, estimate: ObjectEstimate, joint: int, start_state: float | None = None) -> float:
        """The joint state to drive to: `open_margin_*` past the success threshold, inside the limit.

        The threshold counts from `start_state` (the state the episode found the joint in, as
        first estimated) when given, else from the estimate's state.
        """
        cfg = self.config
        return self._goal(estimate, joint, cfg.open_margin_revolute, cfg.open_margin_prismatic, start_state)

    def sufficient_state(self, estimate: ObjectEstimate, joint: int, start_state: float | None = None) -> float:
        """The least joint state worth stopping at: the success threshold plus `min_margin_*`."""
        cfg = self.config
        return self._goal(estimate, joint, cfg.min_margin_revolute, cfg.min_margin_prismatic, start_state)

    # Choosing and checking --------------------------------------------------------------------

    def _goal(self, estimate: ObjectEstimate, joint: int, margin_revolute: float, margin_prismatic: float,
              start_state: float | None) -> float:
        j = self.spec.joints[joint]
        state = float(estimate.joint_state[joint]) if start_state is None else float(start_state)
        margin = margin_revolute if j.type == "revolute" else margin_prismatic
        return open_goal(j.type, state, j.upper, margin, self.success)

    def _choose(self, candidates: list[Candidate], estimate: ObjectEstimate, joint: int | None,
                start_state: float | None = None, clutter: Clutter = Clutter()) -> GraspPlan | PlanFailure:
        """The best-ranked reachable candidate whose whole path checks out; else the longest
        partial opening (a regrasp finishes it); else the last reason a path failed."""
        options = reachable_grasps(self.kinematics, candidates, self.config)
        if isinstance(options, PlanFailure):
            return options
        options.sort(key=lambda o: -o[0])
        last: PlanFailure | None = None
        partial: GraspPlan | None = None
        for _, i, twin, q_grasp in options[: self.config.max_checked]:
            c = candidates[i]
            T = c.T_world_tcp if twin == 0 else flipped(c.T_world_tcp)
            c = Candidate(T, c.width, c.score, c.label, c.part, c.lift)
            checked = self._check_paths(c, q_grasp, estimate, joint, start_state, clutter)
            if isinstance(checked, GraspPlan) and not checked.partial:
                return checked
            if isinstance(checked, GraspPlan):
                if partial is None or checked.target_state > partial.target_state:
                    partial = checked
            else:
                last = checked
        if partial is not None:
            return partial
        assert last is not None
        return last

    def _check_paths(self, c: Candidate, q_grasp: np.ndarray, estimate: ObjectEstimate, joint: int | None,
                     start_state: float | None = None, clutter: Clutter = Clutter()) -> GraspPlan | PlanFailure:
        cfg, kin = self.config, self.kinematics
        # Staging is for a level approach to a shut front; a door already turned down (a regrasp)
        # would put the staging pose under the handle, towards the table.
        staged = self.category in STAGED and abs(float(c.T_world_tcp[2, 2])) < np.sin(np.radians(15.0))
        reach = check_reach(kin, c, q_grasp, cfg, staged, clutter)
        if isinstance(reach, PlanFailure):
            return reach
        phases = list(reach.phases)
        push = c.label.startswith(PUSH_LABELS)
        if not push:
            phases.append(Phase("close", PhaseKind.CLOSE))
        T_part_tcp = invert_transform(estimate.T_world_part[c.part]) @ c.T_world_tcp
        grasp = Grasp(c.T_world_tcp, c.width, c.score)
        if self.spec.task == "pick":
            T_lift = check_lift(kin, c, reach.q_at, cfg, clutter)
            if isinstance(T_lift, PlanFailure):
                return T_lift
            phases += [Phase("lift", PhaseKind.LINEAR, T_world_tcp=T_lift, role=PhaseRole.LIFT),
                       Phase("hold", PhaseKind.HOLD, duration=self.success.hold_time)]
            return GraspPlan(Plan(tuple(phases), grasp), c, reach.q_at, T_part_tcp, q_first=reach.q_first,
                             q_way=reach.q_way, table_contact=c.label.startswith(FLAT_LABELS))
        revolute = estimate.joint_type[joint] == "revolute"
        follows = cfg.hand_follow if revolute and self.category in SLIDING_GRASP else (1.0,)
        enough = self.sufficient_state(estimate, joint, start_state)
        target, follow, partial = check_arc(kin, c, reach.q_at, estimate, joint,
                                            self.target_state(estimate, joint, start_state), enough, follows, cfg,
                                            clutter)
        if isinstance(target, PlanFailure):
            return target
        step = cfg.arc_step if revolute else cfg.line_step
        path = [T for T, _ in actuation_waypoints(c.T_world_tcp, estimate, joint, target, step, follow)]
        return GraspPlan(Plan(tuple(phases), grasp), c, reach.q_at, T_part_tcp, joint, target, q_first=reach.q_first,
                         q_way=reach.q_way, push=push, follow=follow, partial=partial, sufficient_state=enough,
                         actuation_path=np.stack(path) if path else np.zeros((0, 4, 4)))


# Homes before the split (grasping.gripper, grasping.actuation, grasping.rules), for callers on other branches.
from grasping.actuation import hand_motion, joint_motion  # noqa: E402,F401
from grasping.gripper import FINGER_HALF_X, FINGER_TIP, raised, retreat, tcp_pose  # noqa: E402,F401
from grasping.rules import part_points  # noqa: E402,F401

__all__ = ["GraspPlanner", "Planner", "PlannerFactory", "PlannerConfig", "Candidate", "GraspPlan", "PlanFailure",
           "FLAT_LABELS", "PUSH_LABELS"]
