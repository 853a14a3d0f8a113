"""The `flow6d` entry point: help and version without the heavy libraries, subcommands on demand."""
import subprocess
import sys

import pytest

from flow6d_cli import SUBCOMMANDS
from flow6d_cli.main import build_parser, main, version


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_help_and_version_import_no_heavy_library():
    loaded = _modules_after("from flow6d_cli.main import main\n"
                            "for argv in (['--help'], ['--version']):\n"
                            "    try:\n        main(argv)\n    except SystemExit:\n        pass")
    assert not loaded & {"torch", "pybullet", "trimesh", "numpy"}, loaded & {"torch", "pybullet", "trimesh", "numpy"}


def test_version_names_the_distribution(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"flow6d {version()}"
    assert version() != "unknown"  # the test environment installs the package


def test_top_level_help_lists_every_subcommand_with_its_summary(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    for name, summary in SUBCOMMANDS.items():
        assert f"{name} {summary}" in out


def test_only_the_chosen_subcommand_is_built():
    def options(parser, name):
        sub = next(a for a in parser._actions if a.dest == "command")
        return {o for a in sub.choices[name]._actions for o in a.option_strings}

    lazy = build_parser("train")
    assert "--category" in options(lazy, "train") and options(lazy, "generate") == {"-h", "--help"}
    assert "--category" in options(build_parser(None), "generate")  # None builds the whole tree
