"""Procedural object categories (rigid and articulated) written as URDF + meshes."""
from sim.categories.instance import Instance
from sim.categories.registry import (
    ARTICULATED,
    CATEGORIES,
    RIGID,
    build_instance,
    get_category,
    instance_ids,
)
from sim.categories.spec import CategorySpec, JointSpec
from sim.categories.user_object import UserObject, load_user_object

__all__ = [
    "ARTICULATED",
    "CATEGORIES",
    "RIGID",
    "CategorySpec",
    "Instance",
    "JointSpec",
    "build_instance",
    "get_category",
    "instance_ids",
    "load_user_object",
    "UserObject",
]
