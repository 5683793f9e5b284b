"""``graspdb`` console script: one sub-command module per capability in ``graspdb.commands``.

Each module exposes ``register(subparsers)`` and sets ``func`` on its parser; importing is
lazy inside the handlers so ``graspdb --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

# Before numpy loads: on a 2-core machine OpenBLAS's threads fight open3d's and the worker pool.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from models_store.errors import GraspdbError

COMMAND_MODULES = ("store", "classify", "retrieve", "prototypes", "affordance", "plan", "serve", "evaluate")
#: The module of each command (most are named alike): ``main`` imports only the chosen one's.
COMMAND_MODULE = {**{name: name for name in COMMAND_MODULES}, "worker": "serve", "eval": "evaluate"}


#: A value that starts with a minus but is a number or a comma-separated vector, e.g. ``-0.6,0.2,0.5``.
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)[\d.eE+\-,]*$")


def glue_negative_values(argv: list[str]) -> list[str]:
    """``["--viewpoint", "-0.6,0.2,0.5"]`` → ``["--viewpoint=-0.6,0.2,0.5"]``.

    argparse reads a token with a leading minus as an option unless it is a plain negative
    number, so a vector typed with a negative first coordinate is refused; written as
    ``--opt=value`` it is not. Only a long option followed by such a value is joined, so every
    command that takes a vector accepts it as users type it.
    """
    out: list[str] = []
    for token in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and _NEGATIVE_VALUE.match(token):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


class CLIError(Exception):
    """A user-facing error: printed as ``graspdb: error: …`` with exit code 2."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``only`` of that command module's alone.

    ``main`` registers only the module of the command typed: the evaluations import the
    models at registration (7 s), which ``graspdb serve`` or ``graspdb store build`` never use.
    """
    parser = argparse.ArgumentParser(prog="graspdb", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES if only is None else (only,):
        importlib.import_module(f"graspdb.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = glue_negative_values(sys.argv[1:] if argv is None else list(argv))
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(COMMAND_MODULE.get(command)).parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, GraspdbError) as exc:
        print(f"graspdb: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
