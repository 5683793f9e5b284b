"""``graspdb affordance``: suction affordance from an exploration history ([Veres20]).

Prints the same JSON as ``POST /v1/affordance``: per-point success probabilities, centre of
mass and mass with uncertainty, and the next most informative point to try. The object comes
from one of ``--request FILE`` (a request body as the API takes it); ``--points FILE``
(top-surface points, table frame, metres: ``.npy`` (n, 3), JSON, or whitespace/comma separated
text); ``--config N`` (configuration N of the store's simulated suction dataset, seen before
its attempt ``--attempt J``; ``--explore K`` uses its next K recorded attempts as the history).
``--history FILE`` (a JSON list of ``{"position", "force", "torque", "success"}`` or
``{"history": […]}``) and ``--query FILE`` (points as for ``--points``) add to or replace what
the source gave.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "affordance", help="suction affordance, centre of mass and next best grasp from history",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--request", type=Path, help="API request body (JSON)")
    source.add_argument("--points", type=Path, help="object top-surface points file")
    source.add_argument("--config", type=int, help="configuration of the store's dataset")
    parser.add_argument("--attempt", type=int, default=0,
                        help="with --config: observe the object as before this attempt (0)")
    parser.add_argument("--explore", type=int, default=0,
                        help="with --config: use the next K recorded attempts as history")
    parser.add_argument("--history", type=Path, help="history JSON file")
    parser.add_argument("--query", type=Path, help="query points file (default: object points)")
    parser.add_argument("--store", type=Path, help="store directory (default: settings)")
    parser.add_argument("--indent", type=int, default=None, help="pretty-print the JSON")
    parser.set_defaults(func=run)


def _read_json(path: Path):
    from graspdb.cli import CLIError

    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CLIError(f"{path}: cannot read JSON ({exc})") from exc


def read_points(path: Path):
    """Points from ``.npy``, JSON or text; returns an array or nested list (validated later)."""
    import numpy as np

    from graspdb.cli import CLIError

    try:
        if path.suffix == ".npy":
            return np.load(path, allow_pickle=False)
        if path.suffix == ".json":
            data = _read_json(path)
            return data.get("points", data) if isinstance(data, dict) else data
        return np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2)
    except (OSError, ValueError) as exc:
        raise CLIError(f"{path}: cannot read points ({exc})") from exc


def _from_store_dataset(store: Path, config: int, attempt: int, explore: int):
    from graspdb.cli import CLIError
    from models_store.build.affordance import load_affordance_dataset

    dataset = load_affordance_dataset(store)
    if not 0 <= config < dataset.n_configs:
        raise CLIError(f"--config must be in [0, {dataset.n_configs}), got {config}")
    attempts = dataset.attempts_of(config)
    if not 0 <= attempt < len(attempts) or attempt + explore >= len(attempts) or explore < 0:
        raise CLIError(f"--attempt/--explore must fit the {len(attempts)} attempts of "
                       f"configuration {config}")
    frame = attempts[attempt]
    h = dataset.history(attempts[attempt + 1: attempt + 1 + explore], frame)
    history = [{"position": h["position"][i].tolist(), "force": h["force"][i].tolist(),
                "torque": h["torque"][i].tolist(), "success": bool(h["success"][i])}
               for i in range(explore)]
    return dataset.observation(frame), history


def run(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from graspdb.settings import get_settings
    from models_store.errors import GraspdbError
    from workers.affordance.artifacts import load_affordance_model
    from workers.affordance.service import predict_affordance

    store = args.store or get_settings().store_path()
    history, queries = [], None
    try:
        if args.request is not None:
            body = _read_json(args.request)
            if not isinstance(body, dict) or not isinstance(body.get("object"), dict):
                raise CLIError(f"{args.request}: expected {{\"object\": {{\"points\": …}}, …}}")
            points = body["object"].get("points")
            history, queries = body.get("history", []), body.get("query_points")
        elif args.points is not None:
            points = read_points(args.points)
        else:
            points, history = _from_store_dataset(store, args.config, args.attempt, args.explore)
        if args.history is not None:
            data = _read_json(args.history)
            history = data.get("history", data) if isinstance(data, dict) else data
        if args.query is not None:
            queries = read_points(args.query)
        response = predict_affordance(load_affordance_model(store), points, history, queries)
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    json.dump(response, sys.stdout, indent=args.indent)
    sys.stdout.write("\n")
    return 0
