"""The episode recorder logs what the plan carries (its candidates, its opening path); it plans nothing itself."""
from __future__ import annotations

import numpy as np

from grasping.gripper import tcp_pose
from grasping.plan_types import Candidate, GraspPlan, PlanFailure
from grasping.types import Grasp, Phase, PhaseKind, Plan, Reason
from recording import paths
from recording.episodes import EpisodeRecorder
from recording.recorder import NullRecorder


class Capture(NullRecorder):
    """An enabled recorder that keeps what is logged, by entity path."""

    enabled = True

    def __init__(self):
        self.logged: dict[str, list] = {}

    def log(self, path, *archetypes, static=False):
        self.logged.setdefault(path, []).extend(archetypes)


class Robot:
    def T_world_tcp(self):
        return np.eye(4)


class Scene:
    robot = Robot()


def strips(capture: Capture, path: str) -> int:
    return sum(len(a.strips.pa_array) for a in capture.logged.get(path, []) if getattr(a, "strips", None) is not None)


def candidate(x: float, label: str) -> Candidate:
    return Candidate(tcp_pose(np.array([x, 0.0, 0.1]), np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0])),
                     0.05, 1.0, label)


def test_plan_candidates_and_opening_path_are_logged_as_carried():
    rec = Capture()
    recorder = EpisodeRecorder(rec, robot_meshes="none")
    recorder._scene = Scene()  # the hooks before on_plan would set it from the episode
    carried = tuple(candidate(0.4 + 0.01 * k, f"c{k}") for k in range(3))
    path = np.stack([tcp_pose(np.array([0.4, 0.0, 0.1 + 0.01 * k]), np.array([1.0, 0.0, 0.0]),
                              np.array([0.0, 0.0, 1.0])) for k in range(4)])
    chosen = carried[1]
    plan = GraspPlan(Plan((Phase("approach", PhaseKind.LINEAR, T_world_tcp=chosen.T_world_tcp),),
                          Grasp(chosen.T_world_tcp, chosen.width)), chosen, np.zeros(7), np.eye(4), joint=0,
                     target_state=0.5, candidates=carried, actuation_path=path)
    recorder.on_plan(plan)
    assert strips(rec, paths.GRASP_CANDIDATES) == 2 * len(carried)  # a U and a stem per gripper
    (line,) = [a for a in rec.logged[paths.PLAN_PATH] if getattr(a, "strips", None) is not None]
    assert len(line.strips.pa_array[0].values) == 1 + 1 + len(path)  # now, the approach, the opening path
    recorder.on_plan_failure(PlanFailure(Reason.NO_GRASP, "none reachable", carried[:2]), ())
    assert strips(rec, paths.GRASP_REJECTED) == 4
