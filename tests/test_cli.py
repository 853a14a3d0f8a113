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


def _cylinder(path):
    import trimesh

    trimesh.creation.cylinder(radius=0.033, height=0.12).export(path)
    return path


@pytest.mark.parametrize("argv, message", [
    (["episode", "--category", "can", "--object", "{missing}"], "user object file not found"),
    (["episode", "--category", "laptop", "--object", "{can}"], "category laptop is articulated"),
    (["episode", "--category", "can", "--object", "{can}", "--object-scale", "0"], "--object-scale must be positive"),
    (["benchmark", "--categories", "can,box", "--object", "{can}", "--json", "{out}"], "one --categories, not 2"),
    (["episode", "--category", "can", "--clutter", "4-2"], "expected K or LO-HI"),
    (["benchmark", "--categories", "can", "--all-boxes", "--json", "{out}"], "--all-boxes is a declutter setting"),
])
def test_episode_and_benchmark_refuse_a_bad_user_object_or_clutter_in_one_line(argv, message, tmp_path, capsys,
                                                                                   monkeypatch):
    monkeypatch.setenv("FLOW6D_OBJECTS", str(tmp_path / "cache"))
    paths = {"missing": tmp_path / "nope.obj", "can": _cylinder(tmp_path / "can.obj"), "out": tmp_path / "b.json"}
    try:  # argparse exits (2), a bad value found later returns 2
        code = main([a.format(**paths) for a in argv])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err.strip().splitlines()[-1] and "Traceback" not in err  # argparse's usage, then one line


@pytest.mark.slow
def test_a_user_mesh_runs_through_episode_and_benchmark(tmp_path, capsys, monkeypatch):
    import json

    monkeypatch.setenv("FLOW6D_OBJECTS", str(tmp_path / "cache"))
    can = _cylinder(tmp_path / "can.obj")
    assert main(["episode", "--category", "can", "--object", str(can), "--seed", "0", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["success"], result
    out = tmp_path / "b.json"
    assert main(["benchmark", "--categories", "can", "--object", str(can), "--episodes", "1",
                 "--estimator", "flow6d", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["per_category"]["can"]["episodes"] == 1
    # Every episode ran the user's cylinder: the log's instance id is a user object's.
    from sim.categories.registry import USER_ID_BASE

    line = json.loads((tmp_path / "b.jsonl").read_text().splitlines()[-1])
    assert line["info"]["instance_id"] >= USER_ID_BASE


def test_ray_without_the_extra_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # as if the ray extra were not installed
    code = main(["generate", "--category", "can", "--num", "2", "--out", str(tmp_path / "d"), "--ray"])
    err = capsys.readouterr().err
    assert code == 2 and 'pip install -e ".[ray]"' in err.strip().splitlines()[-1] and "Traceback" not in err


def test_object_collision_flag_reaches_the_user_object(tmp_path):
    import argparse

    from flow6d_cli import add_object_arguments, user_object

    p = argparse.ArgumentParser()
    add_object_arguments(p, "the object")
    mesh = tmp_path / "cup.obj"
    args = p.parse_args(["--object", str(mesh), "--object-collision", "coacd"])
    assert user_object(args).decomposition == "coacd"
    assert user_object(p.parse_args(["--object", str(mesh)])).decomposition == "hull"
