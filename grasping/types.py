"""Small value types shared by the grasp planner, the controller and the episode loop."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class Reason(str, enum.Enum):
    """Why a motion, a phase or an episode ended. A `str` enum, so it writes to JSON as its value."""

    SUCCESS = "success"
    NO_GRASP = "no_reachable_grasp"  # the planner found no candidate that passes its checks
    IK_FAILURE = "ik_failure"  # no joint configuration reaches the target pose
    UNREACHABLE = "unreachable"  # IK points exist but no continuous path joins them
    COLLISION = "collision"  # the robot touched a body it must not touch
    STUCK = "stuck"  # the arm stopped following its commanded trajectory
    TIMEOUT = "timeout"  # the motion or the episode ran past its time budget
    SLIP = "slip"  # the object left the fingers after a grasp had closed on it
    EMPTY_GRASP = "empty_grasp"  # the fingers closed on nothing
    ESTIMATOR_ERROR = "estimator_error"  # the pose estimator raised or returned nothing usable
    BAD_INPUT = "bad_input"  # unknown category, missing checkpoint, ...
    WORKER_DIED = "worker_died"  # the benchmark worker running the episode died twice (OOM killer, crash)


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp.

    Attributes:
        T_world_tcp: (4, 4) pose of the tool centre point (see `grasping.robot` for the TCP
            frame: z is the approach direction, y the closing direction of the fingers).
        width: opening (metres, distance between the finger pads) to pre-shape before approach.
        score: planner's preference, higher is better; 0 when unscored.
    """

    T_world_tcp: np.ndarray
    width: float
    score: float = 0.0

    def __post_init__(self) -> None:
        T = np.asarray(self.T_world_tcp, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_tcp must be (4, 4). Got {T.shape}.")
        if not self.width >= 0.0:
            raise ValueError(f"width must be >= 0. Got {self.width}.")
        object.__setattr__(self, "T_world_tcp", T)

    def flipped(self) -> "Grasp":
        """The same grasp turned by pi about the approach (z) axis: a parallel gripper's twin."""
        T = self.T_world_tcp.copy()
        T[:3, :2] = -T[:3, :2]  # R @ Rz(pi) negates the x and y columns
        return Grasp(T, self.width, self.score)


class PhaseKind(str, enum.Enum):
    """How the controller executes a phase."""

    MOVE = "move"  # free joint-space motion to the IK solution of the target
    LINEAR = "linear"  # straight Cartesian TCP line to the target (approach, lift, retreat)
    OPEN = "open"  # open the gripper to `width`
    CLOSE = "close"  # force-limited closing
    HOLD = "hold"  # keep the current command for `duration` seconds


class PhaseRole(str, enum.Enum):
    """What the episode does around a phase besides running it (`PhaseKind` picks how it runs)."""

    MOTION = "motion"  # nothing more
    PREGRASP = "pregrasp"  # in front of the grasp: look again, re-plan if the target moved
    APPROACH = "approach"  # into the grasp: the fingertips may brush the table if the plan says so
    LIFT = "lift"  # up with the object: look again, and it must still be in the fingers


@dataclass(frozen=True)
class Phase:
    """One step of a plan.

    Attributes:
        name: label for logs and failure reasons, e.g. "pregrasp", "approach", "lift".
        kind: how to execute it.
        role: what the episode checks around it (see `PhaseRole`).
        T_world_tcp: (4, 4) TCP target for MOVE and LINEAR, else None. Both also take (N, 4, 4)
            equivalent alternatives (e.g. a grasp and its `flipped()` twin): MOVE goes to the
            reachable one nearest the current joints, LINEAR to the one nearest the current
            TCP orientation.
        width: gripper opening for OPEN (metres), else None.
        duration: seconds for HOLD, else None.
    """

    name: str
    kind: PhaseKind
    T_world_tcp: np.ndarray | None = None
    width: float | None = None
    duration: float | None = None
    role: PhaseRole = PhaseRole.MOTION

    def __post_init__(self) -> None:
        if self.kind in (PhaseKind.MOVE, PhaseKind.LINEAR):
            shape = None if self.T_world_tcp is None else np.shape(self.T_world_tcp)
            ok = shape == (4, 4) or (shape is not None and len(shape) == 3 and shape[1:] == (4, 4)
                                     and shape[0] > 0)
            if not ok:
                raise ValueError(
                    f"phase {self.name!r} ({self.kind.value}) needs a (4, 4) T_world_tcp or (N, 4, 4)"
                    f" alternatives. Got {shape}.")
            object.__setattr__(self, "T_world_tcp", np.asarray(self.T_world_tcp, dtype=np.float64))
        if self.kind is PhaseKind.OPEN and self.width is None:
            raise ValueError(f"phase {self.name!r} (open) needs a width.")
        if self.kind is PhaseKind.HOLD and (self.duration is None or self.duration < 0):
            raise ValueError(f"phase {self.name!r} (hold) needs a duration >= 0. Got {self.duration}.")


@dataclass(frozen=True)
class Plan:
    """An ordered list of phases, with the grasp it was built around (None for scripted plans)."""

    phases: tuple[Phase, ...]
    grasp: Grasp | None = None

    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.phases)


@dataclass
class EpisodeResult:
    """Outcome of one episode, one line of the benchmark log.

    Attributes:
        success: whether the task's success check passed (checked from simulator state).
        reason: `Reason.SUCCESS` or why it failed.
        seed: the episode seed; the same seed reproduces the episode.
        timings: seconds per stage, e.g. {"estimate": 0.08, "plan": 0.3, "sim": 4.2}.
        detail: free text that makes the reason specific, e.g. "phase 'lift': IK failed at 40%".
        info: extra scalars for the log (joint state reached, lift height, ...).
    """

    success: bool
    reason: Reason
    seed: int
    timings: dict[str, float] = field(default_factory=dict)
    detail: str = ""
    info: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """A JSON-ready dict (the reason as its string value)."""
        return {
            "success": bool(self.success),
            "reason": Reason(self.reason).value,
            "seed": int(self.seed),
            "timings": {k: float(v) for k, v in self.timings.items()},
            "detail": self.detail,
            "info": dict(self.info),
        }
