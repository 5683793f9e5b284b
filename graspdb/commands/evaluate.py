"""``graspdb eval NAME``: one evaluation module per paper result in ``graspdb.evals``.

Each evaluation module exposes ``register(subparsers)``; it writes a markdown table and PNG
plots under ``docs/results/`` and shows a progress bar while it runs. Modules whose name starts
with ``_`` hold code shared by evaluations and are not commands.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil

import graspdb.evals


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("eval", help="reproduce a paper's table/figure on our data")
    sub = parser.add_subparsers(dest="evaluation", required=True)
    for info in sorted(pkgutil.iter_modules(graspdb.evals.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"graspdb.evals.{info.name}").register(sub)
