"""Where a URDF's mesh references point: one rule for every reader of robot and object files."""
from __future__ import annotations

from pathlib import Path


def resolve_mesh_filename(filename: str, urdf_dir: Path) -> Path:
    """A `<mesh filename=...>` as a path: `package://` and `file://` prefixes dropped, relative
    names taken from the URDF's folder (pybullet_data's robots name their meshes so)."""
    for prefix in ("package://", "file://"):
        if filename.startswith(prefix):
            filename = filename[len(prefix):]
    path = Path(filename)
    return path if path.is_absolute() else Path(urdf_dir) / path


__all__ = ["resolve_mesh_filename"]
