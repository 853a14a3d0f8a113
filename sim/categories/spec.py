"""What a category is: its parts, its kinematic tree and its symmetry, declared once for all packages.

Canonical object frame (every category): z up, +x the object's front (mug handle, laptop hinge
faces -x so the user side is +x, dishwasher/drawer front), origin at the centre of the axis-aligned
bounding box of the whole object in its rest state (all joint states 0), metres.

Each part p has a part frame: origin at the centre of that part's own rest-state bounding box,
axes parallel to the canonical axes in the rest state; it moves rigidly with the part. `T_cam_part`
in the dataset is the pose of that frame. Part 0 is the root part. Joint j connects `parent` to
`child` (part indices); increasing the joint state opens the object. Revolute states are radians,
prismatic states metres; state 0 is the rest (closed) state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

JointType = Literal["revolute", "prismatic"]
JOINT_TYPES: tuple[str, ...] = ("revolute", "prismatic")


# Units a length may have been given in instead of metres: (metres per unit, name).
_UNITS: tuple[tuple[float, str], ...] = ((0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches"))


def unit_hint(size: float, low: float, high: float, slack: float = 0.05) -> str:
    """The units in which `size` would fall in a plausible range, the likeliest first, e.g.
    "centimetres or millimetres".

    `size` was read as metres; unit u fits when `size` u-units (size * metres-per-u) lies in
    [low * slack, high * 1.5] (slack: a partial view may show little of the object). "" if none fits.
    """
    mid = (max(low, 1e-9) * high) ** 0.5
    fits = sorted((abs(math.log(size * m / mid)), name) for m, name in _UNITS if low * slack <= size * m <= high * 1.5)
    return " or ".join(name for _, name in fits)


@dataclass(frozen=True)
class JointSpec:
    """One joint of a category's kinematic tree."""

    name: str
    parent: int
    child: int
    type: JointType
    # Range from which training states are drawn; the instance's URDF carries the same limits.
    lower: float
    upper: float

    def __post_init__(self) -> None:
        if self.type not in JOINT_TYPES:
            raise ValueError(f"joint type must be one of {JOINT_TYPES}. Got {self.type!r}.")
        if not self.lower <= 0.0 <= self.upper or self.lower >= self.upper:
            raise ValueError(f"joint {self.name}: need lower <= 0 <= upper, lower < upper. Got {self.lower}, {self.upper}.")


@dataclass(frozen=True)
class CategorySpec:
    """A category: part names (root first), joints, symmetry and the perception point budget."""

    name: str
    part_names: tuple[str, ...]
    joints: tuple[JointSpec, ...] = ()
    # Symmetric about the canonical z axis (bottle, bowl, can; mug when its handle is hidden).
    symmetric: bool = False
    # Symmetric only when a feature (the mug handle) is out of view.
    symmetric_when_hidden: bool = False
    # Order n of a discrete rotational symmetry about z: R and R Rz(2 pi k / n) look the same
    # (2 for a box). 1 = none; ignored where `symmetric` (continuous) applies.
    discrete_symmetry: int = 1
    # Looks the same turned upside down (a half turn about its x axis): a can's foot and top, a
    # box's bottom and lid differ by millimetres that the depth camera cannot resolve. Only a
    # toppled object shows it: upright, the up axis settles which end is which.
    flip_symmetric: bool = False
    num_points: int = 1024
    # The task the grasping package runs on this category.
    task: Literal["pick", "open"] = "pick"
    tags: tuple[str, ...] = field(default=())
    # Range of the diagonal of an instance's rest-state box, metres, over the procedural
    # generator's instances (measured on 20 ids per category, rounded outward). Input checks use
    # it to tell a cloud or mesh in millimetres or centimetres from one in metres.
    size_m: tuple[float, float] = (0.0, float("inf"))

    def __post_init__(self) -> None:
        if not 0.0 <= self.size_m[0] < self.size_m[1]:
            raise ValueError(f"{self.name}: size_m must be (low, high) with 0 <= low < high. Got {self.size_m}.")
        if self.discrete_symmetry < 1:
            raise ValueError(f"{self.name}: discrete_symmetry must be >= 1. Got {self.discrete_symmetry}.")
        for j in self.joints:
            if not (0 <= j.parent < len(self.part_names) and 0 < j.child < len(self.part_names)):
                raise ValueError(f"{self.name}: joint {j.name} names a part outside 0..{len(self.part_names) - 1}.")

    def symmetry_order(self, handle_visible: bool = True) -> int:
        """Rotational symmetry about z of one observation: 0 continuous, n >= 1 n-fold (1 = none)."""
        if self.symmetric or (self.symmetric_when_hidden and not handle_visible):
            return 0
        return self.discrete_symmetry

    @property
    def num_parts(self) -> int:
        return len(self.part_names)

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def articulated(self) -> bool:
        return bool(self.joints)
