"""Convex-piece builders: the vocabulary the category generators assemble parts from.

PyBullet collides every URDF collision mesh as its convex hull, so a concave part (a mug wall, a
drawer box) must be built from many convex pieces to collide as it looks. Every function here
returns convex, watertight `trimesh.Trimesh` pieces (or lists of them) in the frame its arguments
are given in (metres), so a part is simply the list of the pieces it is made of.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import trimesh

# Pieces thinner than this along any direction make qhull fail or give degenerate inertia.
MIN_THICKNESS = 2e-4


def hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of (N, 3) points, N >= 4 and not coplanar."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return trimesh.convex.convex_hull(points)


def box(extents: Sequence[float], center: Sequence[float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Axis-aligned box of full side lengths `extents` (3,) around `center` (3,)."""
    half = np.maximum(np.asarray(extents, dtype=np.float64), MIN_THICKNESS) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    return hull(signs * half + np.asarray(center, dtype=np.float64))


def box_between(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    """Axis-aligned box spanning the corners lo (3,) and hi (3,)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return box(hi - lo, (lo + hi) / 2)


def perpendicular_basis(direction: np.ndarray, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors u, v (3,) such that (u, v, direction) is a right-handed orthonormal frame.

    The first lies in the plane of `direction` and `hint` when given (so tube cross-sections keep a
    fixed orientation along a planar path); otherwise any perpendicular is chosen.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    if hint is None or np.linalg.norm(np.cross(d, hint)) < 1e-9:
        hint = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.asarray(hint, dtype=np.float64) - np.dot(hint, d) * d
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def ellipse_section(center: np.ndarray, u: np.ndarray, v: np.ndarray, ru: float, rv: float, sides: int) -> np.ndarray:
    """(sides, 3) points of an ellipse with semi-axes ru along u and rv along v around `center`."""
    a = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    return center + ru * np.cos(a)[:, None] * u + rv * np.sin(a)[:, None] * v


def cylinder_between(p0: Sequence[float], p1: Sequence[float], radius: float, sections: int = 16) -> trimesh.Trimesh:
    """Solid cylinder of `radius` whose axis runs from p0 (3,) to p1 (3,)."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    u, v = perpendicular_basis(p1 - p0)
    ring = ellipse_section(np.zeros(3), u, v, radius, radius, sections)
    return hull(np.concatenate([ring + p0, ring + p1]))


def frustum(r0: float, r1: float, z0: float, z1: float, sections: int = 24, xy: Sequence[float] = (0.0, 0.0)) -> trimesh.Trimesh:
    """Solid truncated cone about a vertical axis at `xy`: radius r0 at height z0, r1 at z1."""
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1)
    c0 = np.array([xy[0], xy[1], z0])
    c1 = np.array([xy[0], xy[1], max(z1, z0 + MIN_THICKNESS)])
    # A zero radius would collapse one ring to a point; a tiny one keeps qhull's input well posed.
    return hull(np.concatenate([c0 + max(r0, MIN_THICKNESS) * ring, c1 + max(r1, MIN_THICKNESS) * ring]))


def revolve_solid(profile: np.ndarray, sections: int = 24) -> list[trimesh.Trimesh]:
    """A solid of revolution about z as stacked frusta.

    Args:
        profile: (K, 2) (radius, z) points with z increasing; any radius profile, because each
            slab between consecutive points is its own convex frustum (a bottle's neck is fine).
        sections: polygon sides of every ring.

    Returns:
        K - 1 convex frusta.
    """
    profile = np.asarray(profile, dtype=np.float64)
    return [frustum(a[0], b[0], a[1], b[1], sections) for a, b in zip(profile[:-1], profile[1:])]


def revolve_shell(outer: np.ndarray, inner: np.ndarray, sections: int = 24) -> list[trimesh.Trimesh]:
    """A thin wall of revolution about z (bowl, mug wall) as annular-sector pieces.

    Args:
        outer: (K, 2) (radius, z) points of the outer surface's profile.
        inner: (K, 2) matching points of the inner surface, one per outer point.
        sections: number of angular sectors.

    Returns:
        (K - 1) * sections convex pieces: each is the hull of a profile quad swept between two
        angles, so the inner surface becomes a polygon of `sections` flat facets.
    """
    outer = np.asarray(outer, dtype=np.float64)
    inner = np.asarray(inner, dtype=np.float64)
    a = np.linspace(0.0, 2 * np.pi, sections + 1)
    pieces = []
    for k in range(len(outer) - 1):
        quad = np.stack([outer[k], outer[k + 1], inner[k], inner[k + 1]])  # (4, 2) radius, z
        for a0, a1 in zip(a[:-1], a[1:]):
            pts = [
                [r * np.cos(t), r * np.sin(t), z] for t in (a0, a1) for r, z in quad
            ]
            pieces.append(hull(np.asarray(pts)))
    return pieces


def ring_sectors(r_in: float, r_out: float, z0: float, z1: float, sections: int = 24) -> list[trimesh.Trimesh]:
    """A flat annulus (a can's rim, a bowl's foot ring) as `sections` convex sectors."""
    outer = np.array([[r_out, z0], [r_out, z1]])
    inner = np.array([[r_in, z0], [r_in, z1]])
    return revolve_shell(outer, inner, sections)


def offset_profile(profile: np.ndarray, thickness: float) -> np.ndarray:
    """Offset a (K, 2) (radius, z) profile inwards (towards the axis, up) by `thickness` along its normals."""
    profile = np.asarray(profile, dtype=np.float64)
    tangent = np.gradient(profile, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    # For a profile climbing upwards and outwards, (-dz, dr) points into the material's inside.
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return profile + thickness * normal


def tube(path: np.ndarray, radius: float, sides: int = 10, hint: np.ndarray | None = None,
         radius_b: float | None = None, closed: bool = False) -> list[trimesh.Trimesh]:
    """A bent bar (mug handle, finger ring, rim) along a polyline as one convex piece per segment.

    Args:
        path: (K, 3) centre-line points.
        radius: cross-section semi-axis in the plane of the path (along `hint`).
        sides: polygon sides of each cross-section.
        hint: (3,) direction of the first semi-axis (`radius`), made perpendicular to each
            segment; for a planar path pass the plane's normal, so every cross-section keeps the
            same orientation. None picks any perpendicular.
        radius_b: the other semi-axis (defaults to `radius`: a round bar).
        closed: join the last point back to the first (a ring).

    Returns:
        K - 1 (or K when closed) convex pieces; neighbours overlap at the joints, so the bar has
        no gaps at the bends.
    """
    path = np.asarray(path, dtype=np.float64)
    if closed:
        path = np.concatenate([path, path[:1]])
    rb = radius if radius_b is None else radius_b
    pieces = []
    for p0, p1 in zip(path[:-1], path[1:]):
        u, v = perpendicular_basis(p1 - p0, hint)
        s0 = ellipse_section(p0, u, v, radius, rb, sides)
        s1 = ellipse_section(p1, u, v, radius, rb, sides)
        pieces.append(hull(np.concatenate([s0, s1])))
    return pieces


def rounded_rectangle(size_u: float, size_v: float, radius: float, corner_sides: int = 6) -> np.ndarray:
    """(4 * corner_sides, 2) convex outline of a rectangle with rounded corners, centred at 0."""
    radius = float(np.clip(radius, 0.0, min(size_u, size_v) / 2 - 1e-6))
    cu, cv = size_u / 2 - radius, size_v / 2 - radius
    outline = []
    for k, (su, sv) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        a = np.linspace(0.0, np.pi / 2, corner_sides) + k * np.pi / 2
        outline.append(np.stack([su * cu + radius * np.cos(a), sv * cv + radius * np.sin(a)], axis=-1))
    return np.concatenate(outline)


def superellipse(size_u: float, size_v: float, exponent: float, sides: int = 24) -> np.ndarray:
    """(sides, 2) outline |u/a|^n + |v/b|^n = 1: n = 2 an ellipse, larger n squarer (lens shapes)."""
    t = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / exponent
    return np.stack([size_u / 2 * np.sign(c) * np.abs(c) ** e, size_v / 2 * np.sign(s) * np.abs(s) ** e], axis=-1)


# Plane coordinates (u, v) and the extrusion axis h for each choice of extrusion direction.
_PLANES = {"x": (1, 2, 0), "y": (0, 2, 1), "z": (0, 1, 2)}


def extrude(outline: np.ndarray, lo: float, hi: float, axis: str = "z",
            offset: Sequence[float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Prism over a convex (K, 2) outline, from `lo` to `hi` along `axis`.

    The outline's (u, v) are (y, z) for axis "x", (x, z) for "y" and (x, y) for "z".
    A non-convex outline is replaced by its hull, because the result must be one convex piece.
    """
    iu, iv, ih = _PLANES[axis]
    outline = np.asarray(outline, dtype=np.float64)
    hi = max(hi, lo + MIN_THICKNESS)
    pts = np.zeros((2 * len(outline), 3))
    for k, h in enumerate((lo, hi)):
        sl = slice(k * len(outline), (k + 1) * len(outline))
        pts[sl, iu], pts[sl, iv], pts[sl, ih] = outline[:, 0], outline[:, 1], h
    return hull(pts + np.asarray(offset, dtype=np.float64))


def bar_handle(center: Sequence[float], length: float, along: str, out: str, standoff: float,
               bar_radius: float, post_radius: float, square: bool = False) -> list[trimesh.Trimesh]:
    """A pull handle: a straight bar held off a surface by two posts.

    Args:
        center: (3,) centre of the bar.
        length: bar length along the axis named by `along` ("x", "y" or "z").
        out: "+x", "-x", ... the surface normal; the surface lies `standoff` behind the bar centre.
        standoff: distance from the surface to the bar's centre line.
        bar_radius, post_radius: cross-section radii (half side lengths when `square`).
        square: square bar and posts instead of round ones.

    Returns:
        Three convex pieces: the bar and its two posts (the posts run into the bar's core).
    """
    center = np.asarray(center, dtype=np.float64)
    e_along, e_out = _signed_axis("+" + along), _signed_axis(out)
    posts = [center + s * e_along * (length / 2 - 1.5 * post_radius) for s in (-1, 1)]
    if square:
        pieces = [box(np.where(e_along != 0, length, 2 * bar_radius), center)]
        post_size = np.where(e_out != 0, standoff, 2 * post_radius)
        return pieces + [box(post_size, p - e_out * standoff / 2) for p in posts]
    pieces = [cylinder_between(center - e_along * length / 2, center + e_along * length / 2, bar_radius)]
    return pieces + [cylinder_between(p - e_out * standoff, p, post_radius, 12) for p in posts]


def knob(base: Sequence[float], out: str, stem_radius: float, stem_length: float, head_radius: float,
         head_length: float) -> list[trimesh.Trimesh]:
    """A round knob on a surface at `base` (3,), sticking out along `out` ("+x", ...): stem and head."""
    base = np.asarray(base, dtype=np.float64)
    e_out = _signed_axis(out)
    stem_end = base + e_out * stem_length
    return [
        cylinder_between(base, stem_end, stem_radius, 16),
        cylinder_between(stem_end - e_out * 1e-3, stem_end + e_out * head_length, head_radius, 20),
    ]


def _signed_axis(name: str) -> np.ndarray:
    """ "+x", "-z", ... -> the unit vector (3,)."""
    if len(name) != 2 or name[0] not in "+-" or name[1] not in "xyz":
        raise ValueError(f"axis must be one of +x, -x, +y, -y, +z, -z. Got {name!r}.")
    return (1.0 if name[0] == "+" else -1.0) * np.eye(3)["xyz".index(name[1])]


def bounds(meshes: Sequence[trimesh.Trimesh]) -> np.ndarray:
    """(2, 3) min and max corner of the box around all the meshes' vertices."""
    verts = np.concatenate([np.asarray(m.vertices) for m in meshes])
    return np.stack([verts.min(axis=0), verts.max(axis=0)])


def concat(pieces: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """All pieces in one mesh (the visual mesh of a part); no boolean union is needed to render."""
    return trimesh.util.concatenate(list(pieces))


def transformed(pieces: Sequence[trimesh.Trimesh], T: np.ndarray) -> list[trimesh.Trimesh]:
    """Copies of the pieces moved by the rigid (4, 4) transform T."""
    out = []
    for p in pieces:
        p = p.copy()
        p.apply_transform(np.asarray(T, dtype=np.float64))
        out.append(p)
    return out
