"""What a generator returns: an object's parts as convex pieces, its joints and grasp features.

An `ObjectModel` is pure geometry in the canonical frame at rest (all joint states 0); it knows
nothing of files. `urdf.py` writes it out and `instance.py` summarises it for the other packages.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from sim.categories import shapes

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True, eq=False)
class Part:
    """One rigid part.

    Attributes:
        pieces: convex pieces in the canonical rest frame; each becomes one collision element.
        color: RGBA in 0..1, for rendering.
        density: kg/m^3, applied to the pieces' volume for the part's mass and inertia.
        visual: a mesh to render instead of the pieces (user objects keep their concave mesh);
            None renders the pieces themselves.
    """

    pieces: tuple[trimesh.Trimesh, ...]
    color: RGBA = (0.7, 0.7, 0.7, 1.0)
    density: float = 1000.0
    visual: trimesh.Trimesh | None = None

    def __post_init__(self) -> None:
        if not self.pieces:
            raise ValueError("a part needs at least one convex piece. Got none.")
        if self.density <= 0:
            raise ValueError(f"density must be > 0. Got {self.density}.")

    def visual_mesh(self) -> trimesh.Trimesh:
        return self.visual if self.visual is not None else shapes.concat(self.pieces)

    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner of the part's rest-state box (pieces and visual together)."""
        return shapes.bounds(self.pieces + ((self.visual,) if self.visual is not None else ()))

    def translated(self, t: np.ndarray) -> Part:
        def move(m: trimesh.Trimesh) -> trimesh.Trimesh:
            m = m.copy()
            m.apply_translation(t)
            return m

        return replace(self, pieces=tuple(move(p) for p in self.pieces),
                       visual=None if self.visual is None else move(self.visual))


@dataclass(frozen=True)
class Feature:
    """Grasp-relevant points (K, 3) in the canonical rest frame and the part (K,) each belongs to."""

    points: np.ndarray
    parts: tuple[int, ...]

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        object.__setattr__(self, "points", pts)
        if len(self.parts) != len(pts):
            raise ValueError(f"a feature needs one part index per point. Got {len(self.parts)} for {len(pts)} points.")


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object at rest: parts (root first), joint lines and features, all in one frame.

    Attributes:
        parts: P parts in the category's part order.
        joint_axes: (J, 3) unit axes; a positive state opens (rotation by the right-hand rule,
            translation along the axis).
        joint_origins: (J, 3) a point on each joint line; for prismatic joints the child part's centre.
        features: name -> Feature; names are the constants of `sim.categories.features`.
    """

    parts: tuple[Part, ...]
    joint_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    joint_origins: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    features: dict[str, Feature] = field(default_factory=dict)

    def __post_init__(self) -> None:
        axes = np.asarray(self.joint_axes, dtype=np.float64).reshape(-1, 3)
        origins = np.asarray(self.joint_origins, dtype=np.float64).reshape(-1, 3)
        if len(axes) != len(origins):
            raise ValueError(f"need one origin per joint axis. Got {len(axes)} axes, {len(origins)} origins.")
        norms = np.linalg.norm(axes, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise ValueError("joint axes must be non-zero.")
        object.__setattr__(self, "joint_axes", axes / norms)
        object.__setattr__(self, "joint_origins", origins)

    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner of the whole object at rest."""
        b = np.stack([p.bounds() for p in self.parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    def centered(self) -> ObjectModel:
        """The same object moved so that its rest-state box is centred at the origin (the canonical frame)."""
        lo, hi = self.bounds()
        t = -(lo + hi) / 2
        return ObjectModel(
            parts=tuple(p.translated(t) for p in self.parts),
            joint_axes=self.joint_axes,
            joint_origins=self.joint_origins + t,
            features={k: Feature(f.points + t, f.parts) for k, f in self.features.items()},
        )


def random_color(rng: np.random.Generator, palette: list[tuple[float, float, float]], jitter: float = 0.06) -> RGBA:
    """One of the palette's RGB colours, jittered, as opaque RGBA rounded to 3 decimals."""
    base = np.asarray(palette[int(rng.integers(len(palette)))], dtype=np.float64)
    rgb = np.clip(base + rng.uniform(-jitter, jitter, 3), 0.0, 1.0)
    return (round(float(rgb[0]), 3), round(float(rgb[1]), 3), round(float(rgb[2]), 3), 1.0)
