"""Procedural object categories (rigid and articulated) written as URDF + meshes."""
