"""A user's own URDF or mesh (OBJ/STL/PLY) as an instance of a category.

The file is re-expressed in the category's conventions and written like a procedural instance:
parts are the URDF's links grouped by movable joint (links under fixed joints merge into their
parent's part), in tree order; geometry moves into the canonical frame; links and joints get the
category's names and limits.

Collision: PyBullet collides every mesh as its convex hull, so a concave mesh needs convex
pieces (the visual mesh is kept unchanged). Two ways, `decomposition`:
- "hull" (default): each connected component's convex hull is one piece (a convex mesh is kept
  as it is). A single concave shell (a one-piece mug) collides as its hull, cavity filled.
- "coacd": CoACD's approximate convex decomposition (the `coacd` extra) splits concave shells
  into convex pieces that follow the cavity; seconds per mesh, once (the build is cached).
"""
from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import numpy as np
import trimesh
import yourdfpy

from sim.categories.cache import cached_build
from sim.categories.handle import with_handle_features
from sim.categories.instance import CACHE_VERSION, Instance, instance_from_model
from sim.categories.model import ObjectModel, Part
from sim.categories.registry import USER_ID_BASE, get_category
from sim.categories.spec import CategorySpec, unit_hint
from sim.categories.urdf import write_urdf
from sim.geometry import euler_to_matrix, invert_transform, make_transform, transform_points, transform_vectors

MESH_SUFFIXES = (".obj", ".stl", ".ply")
# Beyond this many connected components a mesh is triangle soup, not parts: one hull is used.
MAX_COMPONENTS = 64
# Applied to the collision volume, which fills cavities, hence lower than the solid materials'.
USER_DENSITY = 400.0
_PART_COLORS = ((0.6, 0.6, 0.65, 1.0), (0.8, 0.45, 0.2, 1.0), (0.3, 0.55, 0.8, 1.0), (0.5, 0.75, 0.4, 1.0))
_MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
Decomposition = Literal["hull", "coacd"]
DECOMPOSITIONS: tuple[str, ...] = ("hull", "coacd")
# CoACD's concavity threshold: lower makes more, tighter pieces. 0.05 (its default) keeps a mug's
# cavity open with about a dozen to thirty pieces.
COACD_THRESHOLD = 0.05


def load_user_object(category: str, path: Path | str, cache_dir: Path | str,
                     object_frame: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), scale: float = 1.0,
                     decomposition: Decomposition = "hull") -> Instance:
    """Make the file at `path` an instance of `category`, written under `<cache_dir>/<category>/user-<hash>/`.

    Args:
        category: a category name.
        path: a URDF (any category; its movable joints must match the category's tree in number,
            type and parent, in tree order, with state 0 closed and positive states opening) or an
            OBJ/STL/PLY mesh (rigid categories only).
        cache_dir: the instance cache.
        object_frame: (x, y, z, roll, pitch, yaw): the category's canonical frame (z up, +x front)
            in the file's coordinates and units. Its rotation is kept as given; the origin is then
            moved to the centre of the rest-state box, as the canonical convention requires.
        scale: metres per file unit (0.001 for a CAD model in millimetres).
        decomposition: how concave meshes become convex collision pieces: "hull" or "coacd"
            (see the module docstring).

    Returns:
        The instance; its id is USER_ID_BASE plus a hash of the inputs, and it has no features.

    Raises:
        ValueError: unknown category, missing or unparsable file, unsupported format, a mesh for
            an articulated category, a joint structure that does not match, a bad frame/scale,
            or an unknown decomposition (or "coacd" without the coacd package).
    """
    spec = get_category(category)
    if decomposition not in DECOMPOSITIONS:
        raise ValueError(f"decomposition must be one of {DECOMPOSITIONS}. Got {decomposition!r}.")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"user object file not found: {path}")
    try:
        frame = np.asarray(object_frame, dtype=np.float64).reshape(-1)
        scale = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"object frame must be 6 numbers and scale a number. Got {object_frame!r}, {scale!r}.") from None
    if frame.shape != (6,) or not np.all(np.isfinite(frame)):
        raise ValueError(f"object frame must be 6 finite numbers (x y z roll pitch yaw). Got {list(frame)}.")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"object scale must be a positive number. Got {scale}.")
    # Points in the file map to canonical metres by undoing the frame, then scaling.
    T_canon_file = np.diag([scale, scale, scale, 1.0]) @ invert_transform(make_transform(euler_to_matrix(frame[3:]), frame[:3]))

    suffix = path.suffix.lower()
    if suffix == ".urdf":
        model, sources = _model_from_urdf(spec, path, T_canon_file, decomposition)
    elif suffix in MESH_SUFFIXES:
        if spec.articulated:
            raise ValueError(f"category {category} is articulated: give a URDF with its {spec.num_joints} joint(s), "
                             f"not a mesh ({path.name})")
        mesh = _load_mesh(path)
        mesh.apply_transform(T_canon_file)
        part = Part(tuple(convex_pieces(mesh, path.name, decomposition)), _PART_COLORS[0], USER_DENSITY, visual=mesh)
        model, sources = ObjectModel((part,)), [path]
    else:
        raise ValueError(f"unsupported user object format {suffix or '(none)'} for {path.name}; "
                         f"use .urdf, {', '.join(MESH_SUFFIXES)}")
    _check_geometry(spec, model, path, scale)
    if category == "mug":  # the handle region decides when a mug is symmetric (sim.categories.handle)
        model = with_handle_features(model, Path(path).name)
    model = model.centered()

    # "handle-box": user mugs carry a derived handle box since then; older cached builds do not.
    # The default decomposition leaves the key as it was before there was a choice.
    method = () if decomposition == "hull" else (decomposition, COACD_THRESHOLD)
    digest = hashlib.sha256(repr((CACHE_VERSION, "handle-box", category, frame.round(9).tolist(), float(scale))
                                 + method).encode())
    for source in sources:
        digest.update(source.read_bytes())
    key = digest.hexdigest()
    instance_id = USER_ID_BASE + int(key[:12], 16) % 1_000_000

    def build(tmp: Path) -> None:
        urdf_path, mass = write_urdf(spec, model, tmp, robot_name=f"{category}_user_{key[:8]}")
        instance_from_model(spec, model, instance_id, urdf_path, mass).save(tmp)

    return cached_build(Path(cache_dir) / category / f"user-{key[:16]}", build)


@dataclass(frozen=True)
class UserObject:
    """A user's URDF or mesh standing in for instances of a category: `load_user_object`'s
    arguments, as configs (dataset, episode scene) carry them."""

    path: str
    object_frame: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    scale: float = 1.0
    decomposition: Decomposition = "hull"

    def load(self, category: str, cache_dir: Path | str) -> Instance:
        """The instance of `category` it makes (built once into `cache_dir`); see `load_user_object`."""
        return load_user_object(category, self.path, cache_dir, object_frame=self.object_frame, scale=self.scale,
                                decomposition=self.decomposition)


# A user's object may well differ from the procedural instances' sizes, but not by this factor:
# beyond it the file is in other units (or the scale is wrong), and the camera would not frame it.
USER_SIZE_FACTOR = 5.0


def _check_geometry(spec: CategorySpec, model: ObjectModel, path: Path, scale: float) -> None:
    """Refuse non-finite geometry, and sizes far outside the category's, with a scale hint."""
    for p, part in enumerate(model.parts):
        for mesh in part.pieces + ((part.visual,) if part.visual is not None else ()):
            if not np.all(np.isfinite(mesh.vertices)):
                raise ValueError(f"user object {path.name}: part {p} has NaN or infinite vertex coordinates")
    lo, hi = model.bounds()
    size = float(np.linalg.norm(hi - lo))
    low, high = spec.size_m
    if low / USER_SIZE_FACTOR <= size <= high * USER_SIZE_FACTOR:
        return
    file_size = size / scale  # in file units
    unit = unit_hint(file_size, low, high)
    if low / USER_SIZE_FACTOR <= file_size <= high * USER_SIZE_FACTOR:
        fix = "the file looks like metres: try --object-scale 1"
    elif unit:
        metres = {"millimetres": 0.001, "centimetres": 0.01, "inches": 0.0254}[unit.split(" or ")[0]]
        fix = f"the file looks like {unit}: try --object-scale {metres:g}"
    else:
        fix = f"try --object-scale {scale * (low * high) ** 0.5 / size:.3g}"
    raise ValueError(f"user object {path.name} is {size:.4g} m across at --object-scale {scale:g}, but a "
                     f"{spec.name} is {low:g} to {high:g} m; {fix} (metres per file unit)")


def convex_pieces(mesh: trimesh.Trimesh, name: str, decomposition: Decomposition = "hull") -> list[trimesh.Trimesh]:
    """Convex collision pieces of a mesh: itself if convex, else one hull per connected component
    ("hull") or CoACD's pieces ("coacd")."""
    if mesh.is_watertight and mesh.is_convex:
        return [mesh.copy()]
    if decomposition == "coacd":
        return _coacd_pieces(mesh, name)
    components = mesh.split(only_watertight=False)
    if not 1 < len(components) <= MAX_COMPONENTS:
        components = [mesh]
    pieces = []
    for component in components:
        try:
            pieces.append(trimesh.convex.convex_hull(component))
        except Exception:  # qhull rejects flat components (a single quad); they carry no volume
            continue
    return _with_volume(pieces, name)


def _with_volume(pieces: list[trimesh.Trimesh], name: str) -> list[trimesh.Trimesh]:
    """The pieces that enclose volume; an error when none does."""
    pieces = [p for p in pieces if p.volume > 1e-12]
    if not pieces:
        raise ValueError(f"{name}: mesh encloses no volume (flat or empty), so it cannot collide")
    return pieces


def _coacd_pieces(mesh: trimesh.Trimesh, name: str) -> list[trimesh.Trimesh]:
    """CoACD's convex pieces of a mesh (seeded: the same mesh gives the same pieces).

    CoACD runs in a child process of its own: it is native code with its own OpenMP runtime
    beside torch's, and a library that may end the process on a mesh it cannot handle; a child
    that dies becomes a one-line error here instead of taking the caller down.
    """
    try:
        import coacd  # noqa: F401  (the child imports it again; this only checks it is there)
    except ImportError:
        raise ValueError("decomposition 'coacd' needs the coacd package: pip install -e \".[coacd]\"") from None
    import concurrent.futures
    import multiprocessing

    vertices, faces = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    try:
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
            parts = pool.submit(_run_coacd, vertices, faces, COACD_THRESHOLD).result()
    except concurrent.futures.process.BrokenProcessPool:
        raise ValueError(f"{name}: CoACD's process died on this mesh; use --object-collision hull") from None
    return _with_volume([trimesh.Trimesh(v, f) for v, f in parts], name)


def _run_coacd(vertices: np.ndarray, faces: np.ndarray, threshold: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """In the child process: CoACD's pieces as (vertices, faces) arrays."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold, seed=0)
    return [(np.asarray(v, np.float64), np.asarray(f, np.int64)) for v, f in parts]


def _load_mesh(path: Path) -> trimesh.Trimesh:
    try:
        # Unprocessed first: processing drops NaN vertices and their faces without a word.
        raw = trimesh.load(str(path), force="mesh", process=False)
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for broken files
        raise ValueError(f"cannot read mesh {path}: {exc}") from None
    if isinstance(raw, trimesh.Trimesh) and not np.all(np.isfinite(raw.vertices)):
        bad = int((~np.isfinite(raw.vertices)).any(axis=1).sum())
        raise ValueError(f"mesh {path} has {bad} vertices with NaN or infinite coordinates")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh {path} has no triangles")
    return mesh


@dataclass
class _Group:
    """Links that move together (one part): their geometry in the file frame at joint state 0."""

    visuals: list[trimesh.Trimesh] = field(default_factory=list)
    collisions: list[trimesh.Trimesh] = field(default_factory=list)
    links: list[str] = field(default_factory=list)


def _model_from_urdf(spec: CategorySpec, path: Path, T_canon_file: np.ndarray,
                     decomposition: Decomposition = "hull") -> tuple[ObjectModel, list[Path]]:
    try:  # strict XML first: yourdfpy silently "recovers" from broken XML
        ET.parse(path)
        robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False).robot
    except Exception as exc:
        raise ValueError(f"cannot parse URDF {path}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    links = {link.name: link for link in robot.links}
    children = {j.child for j in robot.joints}
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise ValueError(f"URDF {path.name} must be one tree with one root link. Got roots {roots}.")
    for j in robot.joints:
        if j.parent not in links or j.child not in links:
            raise ValueError(f"URDF {path.name}: joint {j.name} connects unknown links {j.parent!r} -> {j.child!r}")
        if j.type not in _MOVABLE and j.type != "fixed":
            raise ValueError(f"URDF {path.name}: joint {j.name} has unsupported type {j.type!r}")

    groups: dict[int, _Group] = {0: _Group()}
    axes, origins, types, parents = {}, {}, {}, {}
    sources = [path]
    movable = 0

    def visit(link_name: str, T_file_link: np.ndarray, group: int) -> None:
        nonlocal movable
        _add_link_geometry(links[link_name], T_file_link, path.parent, groups[group], sources)
        groups[group].links.append(link_name)
        for j in (j for j in robot.joints if j.parent == link_name):
            T_child = T_file_link @ (np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64))
            if j.type == "fixed":
                visit(j.child, T_child, group)
                continue
            if movable >= spec.num_joints:
                raise ValueError(f"URDF {path.name} has more movable joints than the {spec.num_joints} of category {spec.name}")
            k, movable = movable, movable + 1
            child_group = spec.joints[k].child
            groups[child_group] = _Group()
            axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=np.float64)
            axes[k] = T_child[:3, :3] @ axis
            origins[k] = T_child[:3, 3]
            types[k], parents[k] = _MOVABLE[j.type], group
            visit(j.child, T_child, child_group)

    visit(roots[0], np.eye(4), 0)
    found = [types[k] for k in range(movable)]
    wanted = [j.type for j in spec.joints]
    if found != wanted or any(parents[k] != spec.joints[k].parent for k in range(movable)):
        raise ValueError(f"URDF {path.name} joint structure {found} does not match category {spec.name} {wanted} "
                         "(movable joints in tree order, each on the category's parent part)")

    parts = []
    for p in range(spec.num_parts):
        g = groups[p]
        if not g.visuals and not g.collisions:
            raise ValueError(f"URDF {path.name}: part {p} (links {g.links}) has no geometry")
        visual = trimesh.util.concatenate(g.visuals or g.collisions)
        visual.apply_transform(T_canon_file)
        pieces = []
        for mesh in g.collisions or g.visuals:
            mesh = mesh.copy()
            mesh.apply_transform(T_canon_file)
            pieces += convex_pieces(mesh, f"{path.name} part {p}", decomposition)
        parts.append(Part(tuple(pieces), _PART_COLORS[p % len(_PART_COLORS)], USER_DENSITY, visual=visual))
    J = spec.num_joints
    axes_c = transform_vectors(T_canon_file, np.array([axes[k] for k in range(J)]).reshape(J, 3)) if J else np.zeros((0, 3))
    origins_c = transform_points(T_canon_file, np.array([origins[k] for k in range(J)]).reshape(J, 3)) if J else np.zeros((0, 3))
    if not (np.all(np.isfinite(axes_c)) and np.all(np.isfinite(origins_c))):
        raise ValueError(f"URDF {path.name}: a joint axis or origin has NaN or infinite coordinates")
    return ObjectModel(tuple(parts), joint_axes=axes_c, joint_origins=origins_c), sources


def _add_link_geometry(link: yourdfpy.Link, T_file_link: np.ndarray, urdf_dir: Path, group: _Group, sources: list[Path]) -> None:
    for elements, out in ((link.visuals, group.visuals), (link.collisions, group.collisions)):
        for element in elements:
            mesh = _geometry_mesh(element.geometry, urdf_dir, sources)
            T = T_file_link @ (np.eye(4) if element.origin is None else np.asarray(element.origin, dtype=np.float64))
            mesh.apply_transform(T)
            if not np.all(np.isfinite(mesh.vertices)):  # a NaN in an origin, a size or a scale
                raise ValueError(f"URDF link {link.name} has NaN or infinite coordinates (an origin, size or scale)")
            out.append(mesh)


def _geometry_mesh(geometry: yourdfpy.Geometry, urdf_dir: Path, sources: list[Path]) -> trimesh.Trimesh:
    """A URDF <geometry> as a mesh in its element frame."""
    if geometry.box is not None:
        return trimesh.creation.box(extents=geometry.box.size)
    if geometry.cylinder is not None:
        return trimesh.creation.cylinder(radius=geometry.cylinder.radius, height=geometry.cylinder.length, sections=24)
    if geometry.sphere is not None:
        return trimesh.creation.icosphere(subdivisions=2, radius=geometry.sphere.radius)
    if geometry.mesh is not None:
        resolved = Path(yourdfpy.filename_handler_magic(geometry.mesh.filename, dir=str(urdf_dir)))
        if not resolved.is_file():
            raise ValueError(f"mesh file not found: {geometry.mesh.filename} (relative to {urdf_dir})")
        sources.append(resolved)
        mesh = _load_mesh(resolved)
        if geometry.mesh.scale is not None:
            mesh.apply_scale(np.broadcast_to(np.asarray(geometry.mesh.scale, dtype=np.float64), (3,)))
        return mesh
    raise ValueError("URDF geometry element without box, cylinder, sphere or mesh")
