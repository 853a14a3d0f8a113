"""The grasp planner's settings and results, shared by the rules, the feasibility checks and the episode."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasping.free_motion import FreeMotionConfig
from grasping.robot import MAX_WIDTH
from grasping.types import Plan, Reason


@dataclass(frozen=True)
class PlannerConfig:
    """Distances in metres, angles in radians. The success thresholds live in `grasping.success`."""

    # Candidates (grasping.rules) and their clearance
    pregrasp_distance: float = 0.10  # retreat along the approach axis before the straight approach
    table_clearance: float = 0.003  # fingertips stay this far above the table at the grasp
    # Flat objects (scissors: 2 to 3 mm blades) are pinched with the fingertips just off the table.
    flat_clearance: float = 0.0012
    min_side_height: float = 0.045  # side grasps: TCP height so the hand clears the table
    max_width: float = MAX_WIDTH - 0.004
    # Laptop: 2 mm steps the fingers may go lower than the observed lid says, to clear its points.
    lid_drop_steps: int = 3
    # Reachability (grasping.feasibility)
    lift_height: float = 0.22  # straight up after closing (pick); success needs 0.10, a tilting bowl sags
    ik_restarts: int = 8  # random IK restarts per candidate when screening reachability
    max_checked: int = 20  # candidates whose full paths are checked before giving up
    # Open tasks: the joint is driven to the success threshold (grasping.success) plus a margin.
    open_margin_revolute: float = 0.15
    open_margin_prismatic: float = 0.03
    # An arc that leaves the arm's reach before the target is cut short where it still passes
    # the success threshold by this much (the opening only has to be sufficient, not full).
    min_margin_revolute: float = 0.06
    min_margin_prismatic: float = 0.015
    # Fractions of a hinge's rotation the hand follows along the arc, tried in order. Below 1 the
    # grasped bar (dishwasher handle, parallel to the hinge) turns between the pads, or the pushing
    # fingers (laptop) tilt under the lid: a bottom-hinged door turned rigidly with the hand would
    # bring the wrist under the handle and into the table.
    hand_follow: tuple[float, ...] = (1.0, 0.6, 0.35)
    # Largest turn (rad) of the hand relative to the grasped part along the arc: the fingers
    # must stay clear of the door face behind the bar.
    max_relative_turn: float = 0.45
    # Regrasp: where no arc reaches the goal, one that opens at least this much is executed, then
    # the hand lets go and a new grasp of the part, where it now is, continues the opening.
    min_regrasp_progress_revolute: float = 0.2
    min_regrasp_progress_prismatic: float = 0.04
    # The wrist (forearm end to hand) stays this high along an opening motion.
    actuation_wrist_clearance: float = 0.05
    arc_step: float = np.radians(8.0)  # per actuation segment (re-estimated between segments)
    # A planned arc or slide whose segment the table test stops goes on in steps this many
    # times finer, up to the first that it stops too.
    arc_refine: int = 4
    line_step: float = 0.03
    retreat_distance: float = 0.08
    # Open tasks: a free motion goes to this much further back, then a straight line to the
    # pre-grasp, so the arm never swings into the cabinet on its way.
    staging_distance: float = 0.10
    # Arm links (elbow, forearm, wrist) stay this far above the table along every checked path;
    # a free motion that would dip lower goes through a pose `via_height` above its goal.
    arm_clearance: float = 0.07
    via_height: float = 0.15
    # Where neither way is clear, a joint-space search (grasping.free_motion) finds one round the
    # observed points, thinned to one per `search_voxel` cube while it searches.
    free_motion: FreeMotionConfig = field(default_factory=FreeMotionConfig)
    search_voxel: float = 0.01
    # No link's collision hull (`grasping.arm_hulls`, exact where the centre lines are a
    # thickness guess: the wrist housing reaches centimetres below the wrist's line) comes
    # `link_clearance` close to the table unless the path starts or ends that close, nor ever
    # `link_floor` close (tracking error; PyBullet reports contacts a little before touching)
    # unless it starts there.
    link_clearance: float = 0.01
    link_floor: float = 0.005
    # Observed obstacles (grasping.obstacles): every motion keeps the hand's boxes grown by
    # `obstacle_margin` and the arm's centre line (shoulder to flange, `arm_radius` thick) off
    # them; up to `obstacle_tolerance` points inside (depth noise, a thin mask ring) are allowed.
    obstacle_margin: float = 0.005
    arm_radius: float = 0.065
    obstacle_tolerance: int = 2


@dataclass(frozen=True)
class Candidate:
    """A scored grasp and the rule that made it: (4, 4) `T_world_tcp`, opening `width` (m), the
    rule's `label` (unique within a plan), the `part` it holds, and how far a pick lifts it
    (`lift`, m; at least the planner's `lift_height`)."""

    T_world_tcp: np.ndarray
    width: float
    score: float
    label: str
    part: int = 0
    lift: float = 0.0


@dataclass(frozen=True)
class PlanFailure:
    """Why there is no plan; `candidates` are those the checks rejected (for the recording)."""

    reason: Reason
    detail: str
    candidates: tuple[Candidate, ...] = ()


@dataclass(frozen=True)
class GraspPlan:
    """A plan plus what the episode loop needs to run and correct it.

    Attributes:
        plan: the phases up to and including close (pick: then lift and hold).
        candidate: the chosen grasp.
        q_grasp: (7,) joints at the grasp. T_part_tcp: (4, 4) the grasp in the frame of the part
            it holds (from the estimate), to tell whether a new estimate moved the target.
        target_state: open tasks: the joint state to reach. joint: the joint to drive.
        sufficient_state: open tasks: the least state worth stopping at (the success threshold,
            counted from the episode's first estimate, plus a margin); below it a regrasp goes on.
        candidates: every candidate that passed the clearance checks, best first.
        actuation_path: open tasks: (K, 4, 4) TCP poses of the planned opening motion.
    """

    plan: Plan
    candidate: Candidate
    q_grasp: np.ndarray
    T_part_tcp: np.ndarray
    joint: int | None = None
    target_state: float | None = None
    q_first: np.ndarray | None = None  # (7,) joints of the free motion's goal, as checked
    q_way: np.ndarray | None = None  # (K, 7) the free motion's waypoints before q_first, as checked
    table_contact: bool = False  # the fingertips may brush the table (flat objects)
    push: bool = False  # the fingers push the part (closed), rather than grasp it
    follow: float = 1.0  # fraction of the hinge's rotation the hand follows (see PlannerConfig)
    partial: bool = False  # the motion stops short of the goal: a regrasp continues it
    sufficient_state: float | None = None
    candidates: tuple[Candidate, ...] = ()
    actuation_path: np.ndarray | None = None


__all__ = ["PlannerConfig", "Candidate", "PlanFailure", "GraspPlan"]
