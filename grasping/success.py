"""The one success rule: the episode checks it from the simulator, the planner aims past it.

- pick: the object's lowest point stays at least `pick_height` (10 cm) above the table for the
  whole `hold_time` (2 s) after the lift, with both fingers still on it at the end;
- open: the target joint, after the hand has let go, has moved from its initial state by
  max(`open_fraction` (half) of the remaining range, 30 deg | 10 cm), capped at `max_fraction`
  (98 %) of the remaining range so a joint near its limit can still succeed; the object stands
  within `max_tilt_deg` of upright.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SuccessConfig:
    """Success thresholds. Distances in metres, revolute angles in radians."""

    # Pick
    pick_height: float = 0.10
    hold_time: float = 2.0  # seconds the lifted object must stay up
    # Open
    open_fraction: float = 0.5
    min_open_revolute: float = float(np.radians(30.0))
    min_open_prismatic: float = 0.10
    # A 30 deg minimum on a door with 25 deg left could never pass: the need stops short of the limit.
    max_fraction: float = 0.98
    max_tilt_deg: float = 20.0  # an object knocked over this far fails the task

    def __post_init__(self) -> None:
        if self.pick_height <= 0 or self.hold_time < 0:
            raise ValueError(f"pick_height must be > 0 and hold_time >= 0. Got {self.pick_height}, {self.hold_time}.")
        if not 0.0 < self.max_fraction <= 1.0 or not 0.0 <= self.open_fraction <= 1.0:
            raise ValueError(f"open_fraction and max_fraction must be in [0, 1]. "
                             f"Got {self.open_fraction}, {self.max_fraction}.")


def required_opening(joint_type: str, remaining: float, config: SuccessConfig) -> float:
    """How far (rad | m) a joint with `remaining` range to its upper limit must move to count as opened."""
    minimum = config.min_open_revolute if joint_type == "revolute" else config.min_open_prismatic
    return min(max(config.open_fraction * remaining, minimum), remaining * config.max_fraction)


def opened(joint_type: str, initial: float, final: float, upper: float, config: SuccessConfig) -> bool:
    """Whether a joint moved from `initial` to `final` (upper limit `upper`) opened enough."""
    return final - initial >= required_opening(joint_type, upper - initial, config)


def open_goal(joint_type: str, start: float, upper: float, margin: float, config: SuccessConfig) -> float:
    """A joint state to aim at: `margin` past the success threshold counted from `start`, and kept
    0.03 rad | 8 mm off the limit, where the part would be pushed into its stop."""
    need = required_opening(joint_type, upper - start, config)
    return float(min(start + need + margin, upper - (0.03 if joint_type == "revolute" else 0.008)))


def held(lowest: float, config: SuccessConfig) -> bool:
    """Whether the lowest height (m above the table) over the hold passes the pick rule."""
    return lowest >= config.pick_height


__all__ = ["SuccessConfig", "required_opening", "opened", "open_goal", "held"]
