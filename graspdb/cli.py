"""``graspdb`` console script: one sub-command module per capability in ``graspdb.commands``.

Each module exposes ``register(subparsers)`` and sets ``func`` on its parser; importing is
lazy inside the handlers so ``graspdb --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# Before numpy loads: on a 2-core machine OpenBLAS's threads fight open3d's and the worker pool.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from models_store.errors import GraspdbError

COMMAND_MODULES = ("store", "classify", "retrieve", "prototypes", "affordance", "serve", "evaluate")


class CLIError(Exception):
    """A user-facing error: printed as ``graspdb: error: …`` with exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspdb", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"graspdb.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, GraspdbError) as exc:
        print(f"graspdb: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
