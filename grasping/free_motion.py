"""Joint-space free motions round obstacles: RRT-Connect (Kuffner and LaValle, 2000) over a
batched validity test of configurations, then shortcutting.

The planner's free motions are straight lines in joint space, or a move to a pose above the goal
and a straight descent. Where the arm is boxed in (a hand just let go of a door turned down, the
door's top edge beside it, the wrist near a joint limit so that no straight Cartesian line leaves
the place), neither is clear, and a search is what finds the way out. The search knows nothing
of arms: `valid` says which configurations are allowed, and every edge is tested at
`resolution` along its length.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

Validity = Callable[[np.ndarray], np.ndarray]  # (M, D) configurations -> (M,) bool


@dataclass(frozen=True)
class FreeMotionConfig:
    """RRT-Connect's budget and step sizes (radians, max-norm over the joints)."""

    max_samples: int = 300  # random configurations drawn before giving up
    extend: float = 0.35  # the longest step a tree grows by towards a sample
    resolution: float = 0.04  # the spacing at which an edge's configurations are tested
    shortcuts: int = 60  # random shortcut attempts on the path found
    goal_bias: float = 0.1  # chance that a sample is the other tree's root

    def __post_init__(self) -> None:
        if (self.extend <= 0.0 or self.resolution <= 0.0 or self.max_samples < 0 or self.shortcuts < 0
                or not 0.0 <= self.goal_bias <= 1.0):
            raise ValueError("FreeMotionConfig: extend and resolution must be > 0, max_samples and shortcuts "
                             f">= 0, goal_bias in [0, 1]; got {self}")


def edge_points(a: np.ndarray, b: np.ndarray, resolution: float) -> np.ndarray:
    """Configurations (K, D) from a to b (D,) inclusive, no two more than `resolution` apart
    in any coordinate."""
    n = max(int(np.ceil(np.abs(b - a).max() / resolution)), 1)
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


def densify(path: np.ndarray, resolution: float) -> np.ndarray:
    """The piecewise-linear path (K, D) through its waypoints, as configurations (M, D) no two
    more than `resolution` apart in any coordinate; every waypoint kept."""
    path = np.asarray(path, dtype=np.float64)
    return np.concatenate([edge_points(a, b, resolution)[:-1] for a, b in zip(path[:-1], path[1:])] + [path[-1:]])


def edge_valid(a: np.ndarray, b: np.ndarray, valid: Validity, resolution: float) -> bool:
    """Whether every configuration along a -> b passes `valid` (the end b included, a not)."""
    return bool(valid(edge_points(a, b, resolution)[1:]).all())


class _Tree:
    def __init__(self, root: np.ndarray) -> None:
        self.nodes = [root]
        self.parents = [-1]

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(np.asarray(self.nodes) - q, axis=1)))

    def add(self, q: np.ndarray, parent: int) -> int:
        self.nodes.append(q)
        self.parents.append(parent)
        return len(self.nodes) - 1

    def branch(self, i: int) -> list[np.ndarray]:
        """The nodes from the root to node i."""
        out = []
        while i >= 0:
            out.append(self.nodes[i])
            i = self.parents[i]
        return out[::-1]


def _step(a: np.ndarray, b: np.ndarray, extend: float) -> np.ndarray:
    d = np.abs(b - a).max()
    return b if d <= extend else a + (b - a) * (extend / d)


def shortcut(path: np.ndarray, valid: Validity, rng: np.random.Generator, config: FreeMotionConfig) -> np.ndarray:
    """The path (K, D) with random pairs of its waypoints joined directly where that edge is valid."""
    path = [np.asarray(q) for q in path]
    for _ in range(config.shortcuts):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False))
        if j - i > 1 and edge_valid(path[i], path[j], valid, config.resolution):
            path = path[: i + 1] + path[j:]
    return np.stack(path)


def connect(q_start: np.ndarray, q_goal: np.ndarray, valid: Validity, lower: np.ndarray, upper: np.ndarray,
            rng: np.random.Generator, config: FreeMotionConfig = FreeMotionConfig()) -> np.ndarray | None:
    """A valid joint path from q_start to q_goal (D,), or None within the sample budget.

    Args:
        valid: (M, D) -> (M,) bool, the configurations allowed. Both ends must pass it.
        lower, upper: (D,) the box samples are drawn from (the joint limits).
        rng: the source of samples (the caller's, so a seed replays the path).

    Returns:
        (K, D) waypoints, K >= 2, the first q_start and the last q_goal; every edge passes
        `valid` at `config.resolution`.
    """
    q_start, q_goal = np.asarray(q_start, dtype=np.float64), np.asarray(q_goal, dtype=np.float64)
    if not valid(np.stack([q_start, q_goal])).all():
        return None
    if edge_valid(q_start, q_goal, valid, config.resolution):
        return np.stack([q_start, q_goal])
    a, b = _Tree(q_start), _Tree(q_goal)
    a_from_start = True
    for _ in range(config.max_samples):
        target = b.nodes[0] if rng.random() < config.goal_bias else rng.uniform(lower, upper)
        i = a.nearest(target)
        q_new = _step(a.nodes[i], target, config.extend)
        if not edge_valid(a.nodes[i], q_new, valid, config.resolution):
            a, b, a_from_start = b, a, not a_from_start
            continue
        new = a.add(q_new, i)
        # The other tree grows towards the new node until it reaches it or is stopped.
        j = b.nearest(q_new)
        while True:
            q_next = _step(b.nodes[j], q_new, config.extend)
            if not edge_valid(b.nodes[j], q_next, valid, config.resolution):
                break
            j = b.add(q_next, j)
            if np.array_equal(q_next, q_new):  # the trees meet: root of a ... q_new ... root of b
                path = np.stack(a.branch(new) + b.branch(j)[::-1][1:])
                return shortcut(path if a_from_start else path[::-1], valid, rng, config)
        a, b, a_from_start = b, a, not a_from_start
    return None


__all__ = ["FreeMotionConfig", "connect", "densify", "edge_points", "edge_valid", "shortcut"]
