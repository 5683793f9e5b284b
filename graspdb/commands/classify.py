"""``graspdb classify``: ranked grasps of a scene by template classification ([Bohg16]).

``graspdb classify CLOUD --viewpoint X,Y,Z [--top-k K] [--json]``

CLOUD is a PLY or PCD file or a ``.npy`` (N×3 float) of what the depth sensor saw — the
objects and the table they stand on — in any frame; ``--viewpoint`` is the sensor origin in
that frame (metres). ``--json`` prints exactly the ``POST /v1/grasps/classify`` answer
(``{"grasps": [{"pose", "pregrasp", "width", "score", "standoff", "roll"}, …]}``, best first);
without it, a table. ``--grasps FILE`` scores the hand poses in a JSON file (a list of
``{"position", "orientation"}``, or ``{"grasps": […]}`` as ``--json`` prints it) instead of
sampling candidates. ``--server URL`` asks a running service instead of computing in-process:
the cloud goes as the binary body (``graspdb.client``, ``api.binary``), the answer is the same.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from graspdb.defaults import DEFAULT_CANDIDATES, DEFAULT_TOP_K


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """The cloud, viewpoint, poses and store options classify and retrieve share."""
    parser.add_argument("cloud", type=Path, help="PLY, PCD or .npy (N×3) point cloud, metres")
    parser.add_argument("--viewpoint", type=parse_vector, default=None, metavar="X,Y,Z",
                        help="sensor origin in the cloud's frame, metres")
    parser.add_argument("--grasps", type=Path, help="JSON file of hand poses to use instead of sampling")
    parser.add_argument("--max-candidates", type=int, default=DEFAULT_CANDIDATES,
                        help="template origins sampled on the objects (200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of RANSAC and candidate sampling (0)")
    parser.add_argument("--store", type=Path, help="store directory (default: settings)")
    parser.add_argument("--json", action="store_true", help="print the API's JSON answer")
    parser.add_argument("--indent", type=int, default=None, help="pretty-print the JSON")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "classify", help="ranked grasps of a point cloud scene (template classification)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scene_arguments(parser)
    parser.add_argument("--top-k", type=int, default=DEFAULT_TOP_K, help=f"grasps to print ({DEFAULT_TOP_K})")
    parser.add_argument("--server", metavar="URL", default=None,
                        help="ask the service at URL (e.g. http://127.0.0.1:8000; key: GRASPDB_API_KEY) "
                             "instead of computing in-process (--seed and --store are then the server's)")
    parser.set_defaults(func=run)


def parse_vector(text: str) -> list[float]:
    """``"x,y,z"`` → three floats (argparse type)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z numbers, got {text!r}") from None
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}")
    return values


def read_cloud(path: Path):
    """The (n, 3) points of a ``.npy``, PLY or PCD file (validated by the algorithm)."""
    import numpy as np

    from api.clouds import read_cloud_file
    from graspdb.cli import CLIError
    from graspdb.settings import get_settings

    try:
        if path.suffix.lower() == ".npy":
            return np.load(path, allow_pickle=False)
        return read_cloud_file(path.read_bytes(), get_settings().max_points, field=str(path))
    except (OSError, ValueError) as exc:
        raise CLIError(f"{path}: cannot read the cloud ({exc})") from exc


def read_grasps(path: Path | None) -> list[dict] | None:
    """Hand poses from a JSON file, or None."""
    from graspdb.cli import CLIError

    if path is None:
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CLIError(f"{path}: cannot read JSON ({exc})") from exc
    grasps = data.get("grasps") if isinstance(data, dict) else data
    poses = [g.get("pose", g) if isinstance(g, dict) else g for g in grasps] if isinstance(grasps, list) else None
    if poses is None or not all(isinstance(p, dict) and {"position", "orientation"} <= set(p) for p in poses):
        raise CLIError(f"{path}: expected a list of {{\"position\": [x, y, z], \"orientation\": [x, y, z, w]}} "
                       "(or of grasps with a \"pose\", as classify --json prints)")
    return poses


def load_model(store: Path | None):
    from graspdb.settings import get_settings
    from models_store.store import Store
    from workers.classify.service import load_classifier

    return load_classifier(Store.open(store or get_settings().store_path()))


def print_json(doc: dict, indent: int | None) -> None:
    json.dump(doc, sys.stdout, indent=indent, allow_nan=False)
    sys.stdout.write("\n")


def grasp_row(rank: int, g: dict) -> str:
    """One table line: rank, score, stand-off, roll, TCP position (mm) and approach direction."""
    from scipy.spatial.transform import Rotation

    approach = Rotation.from_quat(g["pose"]["orientation"]).as_matrix()[:, 2]
    x, y, z = (1000 * v for v in g["pose"]["position"])
    roll = "-" if g["roll"] is None else g["roll"]
    return (f"{rank:>4} {g['score']:6.3f} {g['standoff']:>3} {roll:>4}  ({x:7.1f}, {y:7.1f}, {z:7.1f})"
            f"  ({approach[0]:+.2f}, {approach[1]:+.2f}, {approach[2]:+.2f})")


GRASP_HEADER = "rank  score  s-off roll  TCP position (mm)            approach"


def ask_server(url: str, points, viewpoint, grasps: list[dict] | None, **options) -> dict:
    """``POST /v1/grasps/classify`` at ``url`` with the cloud as the binary body; the answer (CLIError on failure)."""
    from graspdb.cli import CLIError
    from graspdb.client import Client, JobTimeout, ServiceError, ServiceUnreachable
    from graspdb.settings import get_settings

    key = get_settings().api_key
    try:
        with Client(url, api_key=key.get_secret_value() if key else None) as gdb:
            return gdb.classify(points, viewpoint, grasps, wait=30, **options)
    except (ServiceError, ServiceUnreachable, JobTimeout) as exc:
        raise CLIError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from models_store.errors import GraspdbError
    from workers.classify.service import classify_cloud

    try:
        if getattr(args, "server", None):
            answer = ask_server(args.server, read_cloud(args.cloud), args.viewpoint, read_grasps(args.grasps),
                                top_k=args.top_k, max_candidates=args.max_candidates)
        else:
            answer = classify_cloud(load_model(args.store), read_cloud(args.cloud), args.viewpoint, top_k=args.top_k,
                                    max_candidates=args.max_candidates, grasps=read_grasps(args.grasps), seed=args.seed)
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print_json(answer, args.indent)
    else:
        print(GRASP_HEADER)
        for rank, g in enumerate(answer["grasps"], 1):
            print(grasp_row(rank, g))
    return 0
