"""``graspdb plan``: collaborative grasp planning over every representation ([Brook11]).

``graspdb plan CLOUD --viewpoint X,Y,Z [--naive] [--exclude-object ID …] [--top-k K] [--json]``

CLOUD is a PLY or PCD file or a ``.npy`` (N×3 float) of what the depth sensor saw — the object
and the table it stands on — in any frame; ``--viewpoint`` is the sensor origin in that frame
(metres). ``--json`` prints exactly the ``POST /v1/grasps/plan`` answer (``{"grasps": [{"pose",
"pregrasp", "width", "score", "confidence", "contributions", …}], "hypotheses": [{"object_id",
"probability", "pose", …}], "confidences", "reason", "frame_id"}``, best first); without it, a
table. ``--naive`` is [Brook11]'s naive planner; ``--exclude-object`` (repeatable) removes a
store model from recognition and regression; ``--representation`` (repeatable) fuses only
those; ``--history FILE`` adds earlier attempts (a JSON list of ``{"position", "force",
"torque", "success"}``, as ``POST /v1/affordance`` takes them).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from graspdb.commands.classify import parse_vector, print_json, read_cloud
from graspdb.defaults import DEFAULT_SEED, DEFAULT_TOP_K


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plan", help="collaborative grasp planning: every representation fused ([Brook11])",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("cloud", type=Path, help="PLY, PCD or .npy (N×3) point cloud, metres")
    parser.add_argument("--viewpoint", type=parse_vector, default=None, metavar="X,Y,Z",
                        help="sensor origin in the cloud's frame, metres")
    parser.add_argument("--naive", action="store_true", help="the naive planner: top recognition only")
    parser.add_argument("--exclude-object", action="append", default=[], metavar="ID", dest="exclude",
                        help="store object left out of recognition and regression (repeatable)")
    parser.add_argument("--representation", action="append", default=None, metavar="NAME", dest="representations",
                        help="representation to fuse (repeatable; default: all)")
    parser.add_argument("--history", type=Path, help="JSON file of earlier attempts")
    parser.add_argument("--top-k", type=int, default=DEFAULT_TOP_K, help=f"grasps to print ({DEFAULT_TOP_K})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"seed of segmentation and subsampling ({DEFAULT_SEED})")
    parser.add_argument("--store", type=Path, help="store directory (default: settings)")
    parser.add_argument("--json", action="store_true", help="print the API's JSON answer")
    parser.add_argument("--indent", type=int, default=None, help="pretty-print the JSON")
    parser.set_defaults(func=run)


def read_history(path: Path | None) -> list | None:
    """Attempts from a JSON file (a list, or ``{"history": [...]}`` as ``graspdb affordance`` takes), or None."""
    from graspdb.commands.affordance import _read_json

    if path is None:
        return None
    data = _read_json(path)
    return data.get("history", data) if isinstance(data, dict) else data


def grasp_row(rank: int, g: dict) -> str:
    """Rank, score, eq. 1's confidence, TCP (mm), the proposer and each representation's contribution."""
    x, y, z = (1000 * v for v in g["pose"]["position"])
    parts = " ".join(f"{k}={v:.3f}" for k, v in g["contributions"].items())
    origin = g["source"].get("representation", "?") + (f":{g['source']['object_id']}" if "object_id" in g["source"] else "")
    return f"{rank:>4} {g['score']:6.3f} {g['confidence']:6.3f}  ({x:7.1f}, {y:7.1f}, {z:7.1f})  {origin:<24} {parts}"


def run(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from graspdb.settings import get_settings
    from models_store.errors import GraspdbError
    from models_store.store import Store
    from workers.fusion.model import load_fusion_model
    from workers.fusion.planner import plan_cloud

    try:
        model = load_fusion_model(Store.open(args.store or get_settings().store_path()))
        answer = plan_cloud(model, read_cloud(args.cloud), args.viewpoint, representations=args.representations,
                            naive=args.naive, exclude_objects=args.exclude, history=read_history(args.history),
                            top_k=args.top_k, seed=args.seed)
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print_json(answer, args.indent)
        return 0
    print("hypotheses: " + ", ".join(f"{h['object_id']} {h['probability']:.3f}" for h in answer["hypotheses"]))
    if answer["reason"]:
        print(f"no grasps: {answer['reason']}")
    print("rank  score  conf.  TCP position (mm)            proposed by              contributions")
    for rank, g in enumerate(answer["grasps"], 1):
        print(grasp_row(rank, g))
    return 0
