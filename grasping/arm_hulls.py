"""The Panda links' collision hulls, and the lowest point they reach over a joint path.

PyBullet collides a moving link's mesh as its convex hull, so the lowest point of a link in any
pose is the lowest of its hull's vertices: an exact table test (to PyBullet's 1 mm collision
margin), where the centre-line model of `grasping.feasibility.arm_height` is a thickness
guess. The wrist housing (`panda_link6`) is where that guess fails: it reaches several
centimetres below the wrist's centre line, which an opening motion may bring to 5 cm above the
table (tests/grasping/test_arm_hulls.py keeps a posture with the lines 9.5 cm up and the housing
2.7 cm into the table).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import trimesh
import yourdfpy

from sim.urdf_files import resolve_mesh_filename

# The moving links that must never touch the table (the base, panda_link0, is mounted on it;
# the hand and fingers have their own boxes in `grasping.gripper`).
ARM_LINKS = tuple(f"panda_link{i}" for i in range(1, 8))


@functools.lru_cache(maxsize=4)
def link_hulls(urdf_path: str, names: tuple[str, ...] = ARM_LINKS) -> dict[str, np.ndarray]:
    """Each link's collision hull vertices in its own frame, {name: (V, 3)}, from the URDF's
    collision meshes (their origins and scales applied). Cached per file."""
    urdf = Path(urdf_path)
    robot = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False,
                               load_collision_meshes=False).robot
    links = {link.name: link for link in robot.links}
    hulls = {}
    for name in names:
        if name not in links:
            raise ValueError(f"{urdf}: no link named {name!r}.")
        vertices = []
        for collision in links[name].collisions:
            mesh = collision.geometry.mesh
            if mesh is None:
                raise ValueError(f"{urdf}: link {name!r} has a collision that is not a mesh.")
            path = resolve_mesh_filename(mesh.filename, urdf.parent)
            if not path.is_file():
                raise ValueError(f"{urdf}: link {name!r}'s collision mesh {mesh.filename!r} is not at {path}.")
            v = np.asarray(trimesh.load(str(path), force="mesh").convex_hull.vertices, dtype=np.float64)
            if mesh.scale is not None:
                v = v * np.asarray(mesh.scale, dtype=np.float64)
            T = np.eye(4) if collision.origin is None else np.asarray(collision.origin, dtype=np.float64)
            vertices.append(v @ T[:3, :3].T + T[:3, 3])
        if not vertices:
            raise ValueError(f"{urdf}: link {name!r} has no collision geometry.")
        hulls[name] = np.concatenate(vertices)
    return hulls


def lowest_hull_z(T_world_links: list[np.ndarray], hulls: list[np.ndarray]) -> np.ndarray:
    """World z of the lowest hull vertex over the links: per-link (K, 4, 4) poses and (V, 3)
    hulls -> (K,)."""
    low = np.full(np.asarray(T_world_links[0]).shape[0], np.inf)
    for T, v in zip(T_world_links, hulls):
        T = np.asarray(T)
        z = np.einsum("kj,vj->kv", T[:, 2, :3], v) + T[:, 2, 3:4]
        low = np.minimum(low, z.min(axis=1))
    return low


__all__ = ["ARM_LINKS", "link_hulls", "lowest_hull_z"]
