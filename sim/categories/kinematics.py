"""Forward kinematics of an instance from its rest-state joint lines, without a simulator.

A joint's axis and origin are given in the canonical frame at rest, so the motion of a part is the
composition of the joint motions along its chain, each about its rest-state line.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sim.categories.spec import CategorySpec
from sim.geometry import joint_transform, make_transform

if TYPE_CHECKING:
    from sim.categories.instance import Instance


def link_origins(spec: CategorySpec, joint_origins: np.ndarray) -> np.ndarray:
    """(P, 3) rest-state origin of each part's URDF link in the canonical frame.

    The root link is the canonical frame itself; a child link sits on its joint's line at the
    joint origin (docs/CONTRACTS.md), with canonical axes at rest.
    """
    origins = np.zeros((spec.num_parts, 3))
    for j, joint in enumerate(spec.joints):
        origins[joint.child] = np.asarray(joint_origins[j], dtype=np.float64)
    return origins


def part_motions(spec: CategorySpec, joint_axes: np.ndarray, joint_origins: np.ndarray, joint_state: np.ndarray) -> np.ndarray:
    """(P, 4, 4) rigid motion of every part from rest to `joint_state`, in the canonical frame.

    Args:
        spec: the category (its joints' parents, children and types).
        joint_axes: (J, 3) rest-state axes, canonical frame.
        joint_origins: (J, 3) rest-state points on the joint lines, canonical frame.
        joint_state: (J,) radians or metres.
    """
    q = np.asarray(joint_state, dtype=np.float64).reshape(-1)
    if q.shape[0] != spec.num_joints:
        raise ValueError(f"{spec.name} has {spec.num_joints} joints. Got {q.shape[0]} joint states.")
    motions: list[np.ndarray | None] = [np.eye(4)] + [None] * (spec.num_parts - 1)
    pending = list(range(spec.num_joints))
    while pending:  # a joint can be applied once its parent's motion is known
        ready = [j for j in pending if motions[spec.joints[j].parent] is not None]
        if not ready:
            raise ValueError(f"{spec.name}: joints {pending} do not hang from the root part.")
        for j in ready:
            joint = spec.joints[j]
            local = joint_transform(joint.type, joint_axes[j], joint_origins[j], q[j])
            motions[joint.child] = motions[joint.parent] @ local
            pending.remove(j)
    return np.stack(motions)


def part_poses(spec: CategorySpec, instance: Instance, joint_state: np.ndarray) -> np.ndarray:
    """(P, 4, 4) T_canonical_part: each part's box frame for the given joint states."""
    motions = part_motions(spec, instance.joint_axes, instance.joint_origins, joint_state)
    return motions @ make_transform(np.eye(3), instance.part_centers)
