"""Write an `ObjectModel` as a URDF with OBJ meshes (one visual per part, one collision per piece).

Conventions (docs/CONTRACTS.md): the base link frame is the canonical frame and its inertial
origin is the link origin, so PyBullet's base pose is the canonical pose; each child link's frame
sits on its joint line at the joint origin with canonical axes at rest, so a joint's <origin> has
no rotation and its <axis> is the canonical axis. Everything written is a deterministic function of
the model: the same model gives the same bytes.
"""
from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import trimesh

from sim.categories.kinematics import link_origins
from sim.categories.model import ObjectModel, Part
from sim.categories.spec import CategorySpec

URDF_FILE = "model.urdf"
MESH_DIR = "meshes"

# Joint actuation limits: enough for a Panda to push against, far below what breaks the solver.
EFFORT = {"revolute": 20.0, "prismatic": 60.0}  # N m, N
VELOCITY = {"revolute": 3.0, "prismatic": 1.0}  # rad/s, m/s
# Joint damping as a rate (1/s) times the child's inertia about the axis (or its mass), so a light
# eyeglass temple and a heavy door both settle in about half a second instead of either whipping
# around or freezing.
DAMPING_RATE = 2.0
MIN_INERTIA = 1e-8  # kg m^2; keeps tiny parts well conditioned in the solver


def _fmt(x: float) -> str:
    return f"{float(x) + 0.0:.6f}"  # + 0.0 turns -0.0 into 0.0, so bytes do not depend on sign of zero


def _vec(v: np.ndarray) -> str:
    return " ".join(_fmt(x) for x in np.asarray(v, dtype=np.float64).reshape(-1))


def write_obj(mesh: trimesh.Trimesh, path: Path, offset: np.ndarray) -> None:
    """Write `mesh` shifted by `offset` (3,) as a minimal OBJ (vertices and 1-based faces only)."""
    verts = np.asarray(mesh.vertices, dtype=np.float64) + offset
    lines = [f"v {_vec(v)}" for v in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces)]
    path.write_text("\n".join(lines) + "\n")


def mass_properties(part: Part) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (3,) and inertia (3, 3) about it, summed over the convex pieces.

    Overlapping pieces count twice; the overlaps are small joints between pieces, a few percent.
    """
    masses, coms, inertias = [], [], []
    for piece in part.pieces:
        props = piece.mass_properties if piece.is_volume else trimesh.convex.convex_hull(piece).mass_properties
        masses.append(props["volume"] * part.density)
        coms.append(props["center_mass"])
        inertias.append(np.asarray(props["inertia"]) * part.density)  # trimesh's tensor is for unit density
    m = np.asarray(masses)
    com = (m[:, None] * np.asarray(coms)).sum(axis=0) / m.sum()
    total = np.zeros((3, 3))
    for mi, ci, Ii in zip(m, coms, inertias):
        d = np.asarray(ci) - com
        total += Ii + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))  # parallel-axis theorem
    return float(m.sum()), com, total


def _shift_inertia(inertia: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Inertia about a point displaced by `d` from the centre of mass (parallel-axis theorem)."""
    return inertia + mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))


def _inertial_xml(mass: float, com: np.ndarray, inertia: np.ndarray, at_origin: bool) -> str:
    """<inertial> in the link frame, never rotated; `at_origin` pins it to the link origin (base link).

    PyBullet reports a base's pose as its inertial frame, so the base's inertial frame must be its
    link frame; and it expresses joint axes in the child's inertial frame, so a rotated one would
    make `getJointInfo` disagree with the URDF. Hence the inertia is written in link axes without
    its (small) products of inertia.
    """
    if at_origin:
        inertia, com = _shift_inertia(inertia, mass, -com), np.zeros(3)
    diag = np.maximum(np.diag(inertia), MIN_INERTIA)
    return (
        f'    <inertial>\n      <origin xyz="{_vec(com)}" rpy="0 0 0"/>\n      <mass value="{_fmt(mass)}"/>\n'
        f'      <inertia ixx="{diag[0]:.6e}" ixy="0" ixz="0" iyy="{diag[1]:.6e}" iyz="0" izz="{diag[2]:.6e}"/>\n'
        "    </inertial>\n"
    )


def write_urdf(spec: CategorySpec, model: ObjectModel, out_dir: Path, robot_name: str) -> tuple[Path, float]:
    """Write `<out_dir>/model.urdf` and `<out_dir>/meshes/*.obj` for a centred model.

    Args:
        spec: the category: link names (part names), joint names, types, parents and limits.
        model: geometry in the canonical rest frame, parts and joints in the spec's order.
        out_dir: an existing, empty folder.
        robot_name: the URDF's robot name.

    Returns:
        The URDF path and the object's total mass (kg).
    """
    if len(model.parts) != spec.num_parts or len(model.joint_axes) != spec.num_joints:
        raise ValueError(f"{spec.name}: model has {len(model.parts)} parts and {len(model.joint_axes)} joints; "
                         f"the category needs {spec.num_parts} and {spec.num_joints}.")
    out_dir = Path(out_dir)
    (out_dir / MESH_DIR).mkdir()
    origins = link_origins(spec, model.joint_origins)
    link_inertia: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}  # mass, COM, inertia about it (link frame)
    total_mass = 0.0
    xml = [f"<?xml version=\"1.0\"?>\n<robot name={quoteattr(robot_name)}>\n"]
    for p, (name, part) in enumerate(zip(spec.part_names, model.parts)):
        offset = -origins[p]  # canonical -> link frame: links keep canonical axes at rest
        visual = f"{MESH_DIR}/{name}_visual.obj"
        write_obj(part.visual_mesh(), out_dir / visual, offset)
        mass, com, inertia = mass_properties(part)
        total_mass += mass
        com_link = com + offset
        link_inertia[p] = (mass, com_link, inertia)
        r, g, b, a = part.color
        xml.append(f"  <link name={quoteattr(name)}>\n")
        xml.append(_inertial_xml(mass, com_link, inertia, at_origin=p == 0))
        xml.append(
            f"    <visual>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n"
            f"      <geometry><mesh filename=\"{visual}\"/></geometry>\n"
            f"      <material name=\"{name}_color\"><color rgba=\"{r:.3f} {g:.3f} {b:.3f} {a:.3f}\"/></material>\n"
            "    </visual>\n"
        )
        for k, piece in enumerate(part.pieces):
            collision = f"{MESH_DIR}/{name}_c{k:03d}.obj"
            write_obj(piece, out_dir / collision, offset)
            xml.append(
                f"    <collision>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n"
                f"      <geometry><mesh filename=\"{collision}\"/></geometry>\n    </collision>\n"
            )
        xml.append("  </link>\n")
    for j, joint in enumerate(spec.joints):
        axis = model.joint_axes[j]
        mass, com, inertia = link_inertia[joint.child]
        if joint.type == "revolute":
            # The child's link origin lies on the axis, so its inertia about the axis follows from the COM offset.
            about = _shift_inertia(inertia, mass, com)
            damping = DAMPING_RATE * float(axis @ about @ axis)
        else:
            damping = DAMPING_RATE * mass
        xml.append(
            f"  <joint name={quoteattr(joint.name)} type=\"{joint.type}\">\n"
            f"    <parent link={quoteattr(spec.part_names[joint.parent])}/>\n"
            f"    <child link={quoteattr(spec.part_names[joint.child])}/>\n"
            f"    <origin xyz=\"{_vec(origins[joint.child] - origins[joint.parent])}\" rpy=\"0 0 0\"/>\n"
            f"    <axis xyz=\"{_vec(axis)}\"/>\n"
            f"    <limit lower=\"{_fmt(joint.lower)}\" upper=\"{_fmt(joint.upper)}\" "
            f"effort=\"{_fmt(EFFORT[joint.type])}\" velocity=\"{_fmt(VELOCITY[joint.type])}\"/>\n"
            f"    <dynamics damping=\"{damping:.6e}\" friction=\"0\"/>\n"
            "  </joint>\n"
        )
    xml.append("</robot>\n")
    path = out_dir / URDF_FILE
    path.write_text("".join(xml))
    return path, total_mass
