"""The handle region of a mug given as a mesh: what makes a user mug asymmetric when it shows.

Procedural mugs carry their handle's box (`features.HANDLE_BOX_MIN/MAX`); a user's mesh carries
none, so every view of it would be scored as asymmetric. `handle_features` derives the box from
the mesh, in the canonical frame (z up, the handle towards +x, as the category defines):

1. The body's axis and wall radius come from the handle-free -x half: its y extent gives the
   axis's y, its -x extreme plus that radius the axis's x, its farthest vertex the wall radius.
2. Handle vertices are those on the +x side farther than the wall radius plus `clearance` from
   the axis.
3. The box spans them, starting `clearance` outside the wall (as for procedural mugs), so wall
   points never count as handle points.
A mug without such vertices (a plain cup) gets no box: it is symmetric in every view.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from sim.categories import features as F
from sim.categories.model import Feature, ObjectModel

MIN_HANDLE_VERTICES = 4


def handle_box(vertices: np.ndarray, clearance: float = 0.002) -> tuple[np.ndarray, np.ndarray] | None:
    """(min (3,), max (3,)) of the handle's box from a mug's (V, 3) canonical-frame vertices, or None."""
    v = np.asarray(vertices, dtype=np.float64)
    y_c = (v[:, 1].min() + v[:, 1].max()) / 2
    radius = (v[:, 1].max() - v[:, 1].min()) / 2
    x_c = v[:, 0].min() + radius
    rho = np.hypot(v[:, 0] - x_c, v[:, 1] - y_c)
    wall = rho[v[:, 0] <= x_c].max()
    handle = v[(v[:, 0] > x_c) & (rho > wall + clearance)]
    if len(handle) < MIN_HANDLE_VERTICES:
        return None
    lo, hi = handle.min(axis=0), handle.max(axis=0)
    if hi[1] - lo[1] > wall:  # wider than the body's radius: not a handle on +x (the -x half had it)
        return None
    lo[0] = x_c + wall + clearance
    return lo, hi


# Where else a handle may point: the rotation that brings that side onto +x, and the extra yaw of
# the --object-frame that would fix it.
_TURNS = {"-x": (np.diag([-1.0, -1.0, 1.0]), np.pi), "+y": (np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]), np.pi / 2),
          "-y": (np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), -np.pi / 2)}


def with_handle_features(model: ObjectModel, name: str = "the mug") -> ObjectModel:
    """`model` (a mug, canonical frame) with its handle box added to its features, when it has one.

    Raises:
        ValueError: the handle points along another axis than +x (a frame to fix, with a hint).
    """
    vertices = np.concatenate([np.asarray(p.visual_mesh().vertices) for p in model.parts])
    box = handle_box(vertices)
    if box is None:
        for side, (R, yaw) in _TURNS.items():
            if handle_box(vertices @ R.T) is not None:
                raise ValueError(f"{name}: its handle points along {side} of the canonical frame, but a mug's "
                                 f"handle is on +x; add {yaw:+.4f} rad to the yaw of --object-frame")
        return model
    feats = {**model.features, F.HANDLE_BOX_MIN: Feature([box[0]], (0,)), F.HANDLE_BOX_MAX: Feature([box[1]], (0,))}
    return replace(model, features=feats)


__all__ = ["handle_box", "with_handle_features"]
