"""`Instance`: what the other packages know of a built object, and its `instance.json` form.

An instance is one object (procedural or user-supplied) written as URDF + meshes; this record
holds the URDF's path and the rest-state geometry and joints in the canonical frame, so nobody
needs to reopen the URDF to know part boxes, joint lines or grasp features.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.categories import features as F
from sim.categories.kinematics import link_origins
from sim.categories.model import ObjectModel
from sim.categories.spec import CategorySpec
from sim.geometry import make_transform

INSTANCE_FILE = "instance.json"
# Bump when a generator or the file layout changes: cached instances of another version are rebuilt.
CACHE_VERSION = 2
# Floats in instance.json are rounded so the file's bytes do not depend on last-bit noise.
_DECIMALS = 9


@dataclass(frozen=True, eq=False)
class Instance:
    """One object instance of a category, as written to disk.

    Attributes:
        category: category name (a key of `sim.categories.CATEGORIES`).
        instance_id: procedural id (train [0, 1e6), test [1e6, 2e6)) or a user object's id (>= 2e6).
        urdf_path: absolute path of the URDF.
        part_link_names: (P,) URDF link name of each part; part 0 is the base link.
        T_link_part: (P, 4, 4) each part's box frame in its URDF link frame.
        part_extents: (P, 3) full side lengths of each part's rest-state box.
        part_centers: (P, 3) centre of each part's rest-state box, canonical frame.
        joint_names: (J,) URDF joint names, in the category's joint order.
        joint_types: (J,) "revolute" or "prismatic".
        joint_axes: (J, 3) unit axes at rest, canonical frame.
        joint_origins: (J, 3) points on the joint lines at rest, canonical frame (a child link's origin).
        joint_limits: (J, 2) lower, upper (radians or metres), as in the URDF.
        extents: (3,) full side lengths of the whole object's rest-state box (centred at the origin).
        features: grasp features (see `sim.categories.features`): name -> list of [x, y, z]
            points in the canonical rest frame, and name + "_parts" -> the part index of each.
        mass: total mass in kg.
    """

    category: str
    instance_id: int
    urdf_path: Path
    part_link_names: tuple[str, ...]
    T_link_part: np.ndarray
    part_extents: np.ndarray
    part_centers: np.ndarray
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    joint_axes: np.ndarray
    joint_origins: np.ndarray
    joint_limits: np.ndarray
    extents: np.ndarray
    features: dict[str, list]
    mass: float

    @property
    def num_parts(self) -> int:
        return len(self.part_link_names)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def feature(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(K, 3) points of feature `name` in the canonical rest frame and (K,) their part indices."""
        if name not in self.features:
            raise KeyError(f"{self.category} instance has no feature {name!r}; it has: {sorted(self.features)}")
        points = np.asarray(self.features[name], dtype=np.float64).reshape(-1, 3)
        parts = np.asarray(self.features.get(name + F.PART_SUFFIX, [0] * len(points)), dtype=np.int64)
        return points, parts

    # instance.json ------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; the URDF path is stored relative to the instance's own folder."""
        def arr(a: np.ndarray) -> list:
            return (np.round(np.asarray(a, dtype=np.float64), _DECIMALS) + 0.0).tolist()  # + 0.0: no -0.0

        return {
            "cache_version": CACHE_VERSION,
            "category": self.category,
            "instance_id": int(self.instance_id),
            "urdf": self.urdf_path.name,
            "part_link_names": list(self.part_link_names),
            "T_link_part": arr(self.T_link_part),
            "part_extents": arr(self.part_extents),
            "part_centers": arr(self.part_centers),
            "joint_names": list(self.joint_names),
            "joint_types": list(self.joint_types),
            "joint_axes": arr(self.joint_axes),
            "joint_origins": arr(self.joint_origins),
            "joint_limits": arr(self.joint_limits),
            "extents": arr(self.extents),
            "features": {k: (arr(v) if not k.endswith(F.PART_SUFFIX) else [int(i) for i in v])
                         for k, v in sorted(self.features.items())},
            "mass": round(float(self.mass), _DECIMALS),
        }

    def save(self, directory: Path) -> Path:
        """Write `instance.json` into `directory` (the folder holding the URDF)."""
        path = Path(directory) / INSTANCE_FILE
        path.write_text(json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n")
        return path

    @classmethod
    def load(cls, directory: Path) -> Instance:
        """Read `<directory>/instance.json`; raises ValueError if it is missing, unreadable or stale."""
        directory = Path(directory).resolve()
        try:
            d = json.loads((directory / INSTANCE_FILE).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {directory / INSTANCE_FILE}: {exc}") from None
        if d.get("cache_version") != CACHE_VERSION:
            raise ValueError(f"{directory / INSTANCE_FILE} has cache version {d.get('cache_version')}, not {CACHE_VERSION}")
        num_parts = len(d["part_link_names"])
        return cls(
            category=d["category"],
            instance_id=int(d["instance_id"]),
            urdf_path=directory / d["urdf"],
            part_link_names=tuple(d["part_link_names"]),
            T_link_part=np.asarray(d["T_link_part"], dtype=np.float64).reshape(num_parts, 4, 4),
            part_extents=np.asarray(d["part_extents"], dtype=np.float64).reshape(num_parts, 3),
            part_centers=np.asarray(d["part_centers"], dtype=np.float64).reshape(num_parts, 3),
            joint_names=tuple(d["joint_names"]),
            joint_types=tuple(d["joint_types"]),
            joint_axes=np.asarray(d["joint_axes"], dtype=np.float64).reshape(-1, 3),
            joint_origins=np.asarray(d["joint_origins"], dtype=np.float64).reshape(-1, 3),
            joint_limits=np.asarray(d["joint_limits"], dtype=np.float64).reshape(-1, 2),
            extents=np.asarray(d["extents"], dtype=np.float64),
            features=d["features"],
            mass=float(d["mass"]),
        )


def instance_from_model(spec: CategorySpec, model: ObjectModel, instance_id: int, urdf_path: Path, mass: float) -> Instance:
    """The `Instance` record of `model` (already centred) written as `urdf_path` with total `mass`."""
    bounds = np.stack([p.bounds() for p in model.parts])  # (P, 2, 3)
    centers = bounds.mean(axis=1)
    lo, hi = model.bounds()
    features: dict[str, list] = {}
    for name, feat in model.features.items():
        features[name] = feat.points.tolist()
        features[name + F.PART_SUFFIX] = list(feat.parts)
    return Instance(
        category=spec.name,
        instance_id=int(instance_id),
        urdf_path=Path(urdf_path),
        part_link_names=spec.part_names,
        T_link_part=make_transform(np.eye(3), centers - link_origins(spec, model.joint_origins)),
        part_extents=bounds[:, 1] - bounds[:, 0],
        part_centers=centers,
        joint_names=tuple(j.name for j in spec.joints),
        joint_types=tuple(j.type for j in spec.joints),
        joint_axes=model.joint_axes.copy(),
        joint_origins=model.joint_origins.copy(),
        joint_limits=np.array([[j.lower, j.upper] for j in spec.joints], dtype=np.float64).reshape(-1, 2),
        extents=hi - lo,
        features=features,
        mass=float(mass),
    )
