"""`flow6d`: one console script, one subcommand per job."""
from __future__ import annotations

import argparse
import os
import sys

from flow6d_cli import benchmark, episode, evaluate, generate, train

SUBCOMMANDS = (generate, train, evaluate, episode, benchmark)


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flow6d",
        description=(
            "Simulation-driven grasping around Flow6D, a category-level 6D pose estimator: "
            "generate synthetic data, train and evaluate the estimator, run grasp episodes."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
