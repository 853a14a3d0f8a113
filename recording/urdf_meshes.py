"""A URDF's visual (or collision) geometry as one triangle mesh per link, ready for `log_mesh`.

The model is read by yourdfpy; trimesh loads the mesh files (OBJ, STL, ...) and makes the boxes,
cylinders and spheres, each placed by its `<origin>` in the link frame, with per-vertex colours (from the mesh's
texture or material when it has one, else the URDF material colour). Results are cached per file,
so a benchmark that records many episodes parses the Panda once.
"""
from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.geometry import transform_points, transform_vectors
from sim.urdf_files import resolve_mesh_filename

GEOMETRY_KINDS = ("visual", "collision")
DEFAULT_RGB = (180, 180, 180)  # links whose URDF gives no colour

_logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class LinkMesh:
    """One link's geometry in its URDF link frame.

    Attributes:
        vertices: (V, 3) float32 metres. faces: (F, 3) uint32. normals: (V, 3) float32 unit.
        colors: (V, 3) uint8 RGB.
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    colors: np.ndarray

    @property
    def num_faces(self) -> int:
        return int(len(self.faces))


def load_link_meshes(urdf_path: str | Path, kind: str = "visual") -> dict[str, LinkMesh]:
    """Link name -> its merged `kind` geometry, for every link that has some, in URDF order.

    Args:
        urdf_path: the URDF; relative and `package://` mesh paths resolve against its folder
            (as pybullet resolves them for pybullet_data's robots).
        kind: "visual" or "collision".

    Raises:
        ValueError: unknown kind, or a file that is not a URDF.
        FileNotFoundError: no file at `urdf_path`.
    """
    if kind not in GEOMETRY_KINDS:
        raise ValueError(f"kind must be one of {GEOMETRY_KINDS}. Got {kind!r}.")
    path = Path(urdf_path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"no URDF at {path}")
    # The modification time is part of the key: a rebuilt instance is read again.
    return _load(str(path), path.stat().st_mtime_ns, kind)


@functools.lru_cache(maxsize=32)
def _load(path: str, mtime_ns: int, kind: str) -> dict[str, LinkMesh]:
    robot = _parse(path)
    folder = Path(path).parent
    # Named materials may be defined at the top level or inline on first use (pybullet_data's Panda).
    elements = [e for link in robot.links for e in (link.visuals if kind == "visual" else link.collisions)]
    materials = {m.name: _rgb(m) for m in list(robot.materials) + [getattr(e, "material", None) for e in elements]
                 if m is not None and m.name and _rgb(m) is not None}
    out: dict[str, LinkMesh] = {}
    for link in robot.links:
        parts = []
        for element in link.visuals if kind == "visual" else link.collisions:
            part = _element_mesh(element, folder, materials)
            if part is not None:
                parts.append(part)
        if parts:
            out[link.name] = _concatenate(parts)
    return out


def _parse(path: str):
    """The URDF's model (yourdfpy's `Robot`), meshes left unloaded: trimesh reads the ones drawn.

    The file is checked to be well-formed XML with a <robot> root first: yourdfpy recovers from
    broken XML silently, and names the problem in a KeyError deep inside otherwise.
    """
    import xml.etree.ElementTree as ET

    import yourdfpy

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{path} is not a URDF: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"{path} is not a URDF (root element <{root.tag}>).")
    try:
        return yourdfpy.URDF.load(path, build_scene_graph=False, load_meshes=False, load_collision_meshes=False).robot
    except Exception as exc:  # yourdfpy reports a malformed model in its own exception types
        raise ValueError(f"{path} is not a readable URDF: {exc}") from None


def _rgb(material) -> tuple[int, int, int] | None:
    color = getattr(material, "color", None)
    if color is None or color.rgba is None:
        return None
    return tuple(int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in np.asarray(color.rgba, dtype=np.float64)[:3])


def _element_mesh(element, folder: Path, materials: dict) -> LinkMesh | None:
    import trimesh  # a dataset recorder that never logs a URDF does not pay for trimesh

    geometry = element.geometry
    if geometry is None:
        return None
    material = getattr(element, "material", None)
    rgb = None if material is None else (_rgb(material) or materials.get(material.name))
    colors = None
    if geometry.mesh is not None:
        file = resolve_mesh_filename(geometry.mesh.filename or "", folder)
        try:
            mesh = trimesh.load(file, force="mesh")
        except (OSError, ValueError) as exc:
            _logger.warning("cannot load mesh %s: %s; link drawn without it", file, exc)
            return None
        if geometry.mesh.scale is not None:
            mesh.apply_scale(np.broadcast_to(np.asarray(geometry.mesh.scale, dtype=np.float64), (3,)))
        colors = _mesh_colors(mesh)
    elif geometry.box is not None:
        mesh = trimesh.creation.box(extents=np.asarray(geometry.box.size, dtype=np.float64))
    elif geometry.cylinder is not None:
        mesh = trimesh.creation.cylinder(radius=float(geometry.cylinder.radius), height=float(geometry.cylinder.length))
    elif geometry.sphere is not None:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=float(geometry.sphere.radius))
    else:
        return None
    if len(mesh.faces) == 0:
        return None
    if colors is None:
        colors = np.tile(np.asarray(rgb or DEFAULT_RGB, dtype=np.uint8), (len(mesh.vertices), 1))
    T = np.eye(4) if element.origin is None else np.asarray(element.origin, dtype=np.float64)
    return LinkMesh(
        vertices=transform_points(T, np.asarray(mesh.vertices, dtype=np.float64)).astype(np.float32),
        faces=np.asarray(mesh.faces, dtype=np.uint32),
        normals=transform_vectors(T, np.asarray(mesh.vertex_normals, dtype=np.float64)).astype(np.float32),
        colors=colors,
    )


def _mesh_colors(mesh) -> np.ndarray | None:
    """(V, 3) colours the mesh file itself carries (texture or material), or None."""
    visual = mesh.visual
    if getattr(visual, "kind", None) is None:
        return None
    try:
        # A texture is sampled at each vertex's UV; a material colour is spread over the vertices.
        colors = np.asarray(visual.to_color().vertex_colors if visual.kind == "texture" else visual.vertex_colors)
    except (AttributeError, ValueError, IndexError):
        return None
    if colors.shape[0] != len(mesh.vertices):
        return None
    return colors[:, :3].astype(np.uint8)


def _concatenate(parts: list[LinkMesh]) -> LinkMesh:
    if len(parts) == 1:
        return parts[0]
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return LinkMesh(
        vertices=np.concatenate([p.vertices for p in parts]),
        faces=np.concatenate([p.faces + np.uint32(o) for p, o in zip(parts, offsets)]),
        normals=np.concatenate([p.normals for p in parts]),
        colors=np.concatenate([p.colors for p in parts]),
    )


__all__ = ["LinkMesh", "load_link_meshes", "GEOMETRY_KINDS"]
