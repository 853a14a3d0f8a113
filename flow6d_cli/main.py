"""`flow6d`: one console script, one subcommand per job."""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib import metadata

from flow6d_cli import SUBCOMMANDS


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


def version() -> str:
    """The installed distribution's version ("unknown" when run from a source tree not installed)."""
    try:
        return metadata.version("flow6d-grasp")
    except metadata.PackageNotFoundError:
        return "unknown"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `flow6d` parser; only `command`'s module is imported (None: every one, for tools that
    want the whole tree), the other subcommands are listed by name and summary."""
    parser = argparse.ArgumentParser(
        prog="flow6d",
        description=(
            "Simulation-driven grasping around Flow6D, a category-level 6D pose estimator: "
            "generate synthetic data, train and evaluate the estimator, run grasp episodes."
        ),
    )
    parser.add_argument("--version", action="version", version=f"flow6d {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, summary in SUBCOMMANDS.items():
        if command is None or name == command:
            importlib.import_module(f"flow6d_cli.{name}").register(sub)
        else:
            sub.add_parser(name, help=summary)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), "")
    parser = build_parser(command if command in SUBCOMMANDS else "")
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("flow6d: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    # OSError: a full disk, a missing or unwritable path; the writers name the file in the message.
    except (CommandError, ValueError, OSError, RuntimeError) as exc:
        if os.environ.get("FLOW6D_TRACEBACK"):
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"flow6d {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
