"""The ten categories: their kinematic trees (declared here, once), id spaces and instance building.

Joint conventions, all with state 0 the closed rest state and a positive state opening:
- laptop `lid_hinge`: revolute about -y through the lid's back bottom edge; 0 lid shut on the base,
  2.0 rad (115 degrees) open a little past upright.
- eyeglasses `left_hinge` / `right_hinge`: revolute about -z / +z through the hinge blocks behind
  the frame's ends; 0 temple folded flat behind the lenses, pi/2 pointing back as worn, 1.65 rad
  slightly splayed.
- scissors `pivot`: revolute about +z through the screw; 0 blades closed, 1.0 rad (57 degrees) open.
- dishwasher `door_hinge`: revolute about +y along the door's outer bottom edge; 0 shut, 1.4 rad
  (80 degrees) almost level.
- drawer `top_slide`, `middle_slide`, `bottom_slide`: prismatic along +x; 0 shut, 0.16 m pulled
  out (every generated drawer is at least 19.5 cm deep).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from sim.categories import articulated, rigid
from sim.categories.cache import cached_build
from sim.categories.instance import Instance, instance_from_model
from sim.categories.model import ObjectModel
from sim.categories.spec import CategorySpec, JointSpec
from sim.categories.urdf import write_urdf

RIGID: tuple[str, ...] = ("bottle", "bowl", "can", "mug", "box")
ARTICULATED: tuple[str, ...] = ("laptop", "eyeglasses", "scissors", "dishwasher", "drawer")

RIGID_POINTS = 1024
ARTICULATED_POINTS = 2048


def _rigid(name: str, **kwargs) -> CategorySpec:
    return CategorySpec(name, ("body",), num_points=RIGID_POINTS, task="pick", tags=("rigid",), **kwargs)


def _articulated(name: str, parts: tuple[str, ...], joints: tuple[JointSpec, ...], task: str,
                 size_m: tuple[float, float] = (0.0, float("inf"))) -> CategorySpec:
    return CategorySpec(name, parts, joints, num_points=ARTICULATED_POINTS, task=task, tags=("articulated",),
                        size_m=size_m)


CATEGORIES: dict[str, CategorySpec] = {
    "bottle": _rigid("bottle", symmetric=True, size_m=(0.15, 0.30)),
    "bowl": _rigid("bowl", symmetric=True, size_m=(0.17, 0.30)),
    "can": _rigid("can", symmetric=True, flip_symmetric=True, size_m=(0.09, 0.20)),
    "mug": _rigid("mug", symmetric_when_hidden=True, size_m=(0.13, 0.21)),
    "box": _rigid("box", discrete_symmetry=2, flip_symmetric=True, size_m=(0.12, 0.30)),
    "laptop": _articulated("laptop", ("base", "lid"), (JointSpec("lid_hinge", 0, 1, "revolute", 0.0, 2.0),), "open",
                           (0.30, 0.45)),
    "eyeglasses": _articulated(
        "eyeglasses",
        ("frame", "left_temple", "right_temple"),
        (JointSpec("left_hinge", 0, 1, "revolute", 0.0, 1.65), JointSpec("right_hinge", 0, 2, "revolute", 0.0, 1.65)),
        "pick", (0.12, 0.17),
    ),
    "scissors": _articulated(
        "scissors", ("lower_blade", "upper_blade"), (JointSpec("pivot", 0, 1, "revolute", 0.0, 1.0),), "pick",
        (0.12, 0.23)),
    "dishwasher": _articulated("dishwasher", ("body", "door"), (JointSpec("door_hinge", 0, 1, "revolute", 0.0, 1.4),),
                                 "open", (0.55, 0.70)),
    "drawer": _articulated(
        "drawer",
        ("cabinet", "top_drawer", "middle_drawer", "bottom_drawer"),
        tuple(JointSpec(f"{level}_slide", 0, k + 1, "prismatic", 0.0, 0.16)
              for k, level in enumerate(("top", "middle", "bottom"))),
        "open", (0.50, 0.70),
    ),
}

GENERATORS: dict[str, Callable[[int], ObjectModel]] = {
    "bottle": rigid.bottle,
    "bowl": rigid.bowl,
    "can": rigid.can,
    "mug": rigid.mug,
    "box": rigid.box,
    "laptop": articulated.laptop,
    "eyeglasses": articulated.eyeglasses,
    "scissors": articulated.scissors,
    "dishwasher": articulated.dishwasher,
    "drawer": articulated.drawer,
}

# Disjoint id spaces: test shapes come from ids no training run ever sees.
SPLIT_IDS: dict[str, tuple[int, int]] = {"train": (0, 1_000_000), "test": (1_000_000, 2_000_000)}
# User-supplied objects get ids above both spaces (see user_object.py).
USER_ID_BASE = 2_000_000


def get_category(name: str) -> CategorySpec:
    """The spec of category `name`; raises ValueError naming the valid choices."""
    if name not in CATEGORIES:
        raise ValueError(f"unknown category {name!r}; choose from: {', '.join(CATEGORIES)}")
    return CATEGORIES[name]


def instance_ids(split: str, count: int) -> np.ndarray:
    """(count,) int64: the first `count` ids of the split's id space (a prefix, so pools nest).

    Raises:
        ValueError: unknown split, or count outside 0..1_000_000.
    """
    if split not in SPLIT_IDS:
        raise ValueError(f"unknown split {split!r}; choose from: {', '.join(SPLIT_IDS)}")
    lo, hi = SPLIT_IDS[split]
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 0 <= count <= hi - lo:
        raise ValueError(f"count must be in 0..{hi - lo}. Got {count}.")
    return np.arange(lo, lo + count, dtype=np.int64)


def split_of(instance_id: int) -> str:
    """The split an instance id belongs to: "train", "test" or "user"."""
    for split, (lo, hi) in SPLIT_IDS.items():
        if lo <= instance_id < hi:
            return split
    if instance_id >= USER_ID_BASE:
        return "user"
    raise ValueError(f"instance id must be >= 0. Got {instance_id}.")


def generate(category: str, instance_id: int) -> ObjectModel:
    """The procedural geometry of one instance (no files), checked against the category's tree."""
    spec = get_category(category)
    model = GENERATORS[category](_procedural_id(instance_id))
    if len(model.parts) != spec.num_parts or len(model.joint_axes) != spec.num_joints:
        raise AssertionError(f"generator of {category} disagrees with its spec")  # a bug, not bad input
    return model


def build_instance(category: str, instance_id: int, cache_dir: Path | str) -> Instance:
    """Build (or load from the cache) instance `instance_id` of `category`.

    Files go to `<cache_dir>/<category>/<instance_id:07d>/` (model.urdf, meshes/, instance.json),
    written atomically; the result depends only on (category, instance_id), byte for byte.
    """
    spec = get_category(category)
    instance_id = _procedural_id(instance_id)
    directory = Path(cache_dir) / category / f"{instance_id:07d}"

    def build(tmp: Path) -> None:
        model = generate(category, instance_id)
        urdf_path, mass = write_urdf(spec, model, tmp, robot_name=f"{category}_{instance_id:07d}")
        instance_from_model(spec, model, instance_id, urdf_path, mass).save(tmp)

    return cached_build(directory, build)


def _procedural_id(instance_id: object) -> int:
    """`instance_id` as an int, if it is one of the train or test ids; else ValueError."""
    if isinstance(instance_id, (int, np.integer)) and not isinstance(instance_id, bool):
        if 0 <= int(instance_id) < USER_ID_BASE:
            return int(instance_id)
    raise ValueError(f"procedural instance ids are integers in [0, {USER_ID_BASE}). Got {instance_id!r}.")
