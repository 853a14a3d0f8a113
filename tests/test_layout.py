"""The layout rules: the library never imports tools/ or tests/, and argparse lives only in the CLI and tools/."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("sim", "perception", "grasping", "recording")
# Upstream packages each library package may import (sim renders -> perception estimates -> grasping acts).
UPSTREAM = {"sim": {"sim"}, "perception": {"sim", "perception"}, "grasping": {"sim", "perception", "grasping"},
            "recording": {"sim", "perception", "grasping", "recording"}}


def imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def library_modules():
    return [p for pkg in LIBRARY for p in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize("path", library_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_library_modules_import_only_upstream_and_no_scripts(path):
    package = path.relative_to(ROOT).parts[0]
    roots = imported_roots(path)
    assert not roots & {"tools", "tests", "argparse", "flow6d_cli"}, f"{path.relative_to(ROOT)} imports {roots & {'tools', 'tests', 'argparse', 'flow6d_cli'}}"
    downstream = roots & (set(LIBRARY) - UPSTREAM[package])
    assert not downstream, f"{path.relative_to(ROOT)} imports downstream packages {downstream}"


def test_the_layout_check_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import argparse\nfrom tools.pose_report import rows\nfrom grasping import plan_types\n")
    assert {"argparse", "tools", "grasping"} <= imported_roots(bad)
