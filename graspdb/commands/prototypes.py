"""``graspdb prototypes``: the [Detry13] prototype dictionary and its fit to a snapshot.

``graspdb prototypes fit CLOUD --viewpoint X,Y,Z [--top-k K] [--json]`` fits every prototype
to the cloud (a PLY, PCD or ``.npy`` N×3 file of the objects and the table, any frame;
``--viewpoint`` the sensor origin in that frame, metres) and prints the best fits; ``--json``
prints exactly the ``POST /v1/prototypes/fit`` answer (``{"fits": [{"prototype_id",
"preshape", "score", "fitted_pose", "grasp"}, …], "frame_id"}``). ``--workspace
XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX`` and ``--approach-cone AX,AY,AZ,DEG`` give the reachability model.

``graspdb prototypes list [--json]`` prints the dictionary (``GET /v1/prototypes``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from graspdb.commands.classify import parse_vector, print_json, read_cloud
from graspdb.defaults import DEFAULT_PROTOTYPES_TOP_K, DEFAULT_SEED


def parse_numbers(count: int):
    """argparse type: ``count`` comma-separated numbers."""
    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}") from None
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"expected {count} comma-separated numbers, got {text!r}")
        return values

    return parse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("prototypes", help="prototype dictionary ([Detry13]): list it, fit it to a cloud",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="prototypes_command", required=True)
    fit = sub.add_parser("fit", help="fit the prototypes to a point cloud scene")
    fit.add_argument("cloud", type=Path, help="PLY, PCD or .npy (N×3) point cloud, metres")
    fit.add_argument("--viewpoint", type=parse_vector, default=None, metavar="X,Y,Z",
                     help="sensor origin in the cloud's frame, metres")
    fit.add_argument("--visibility", action="store_true",
                     help="accepted for scripts that pass it: the visibility term is always part of the score")
    fit.add_argument("--top-k", type=int, default=DEFAULT_PROTOTYPES_TOP_K, help=f"fits to print ({DEFAULT_PROTOTYPES_TOP_K})")
    fit.add_argument("--workspace", type=parse_numbers(6), metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
                     help="box the TCP must stay in (default: anywhere above the table)")
    fit.add_argument("--approach-cone", type=parse_numbers(4), metavar="AX,AY,AZ,DEG",
                     help="allowed approach directions (default: not from below)")
    fit.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"seed of RANSAC and the annealing ({DEFAULT_SEED})")
    fit.set_defaults(func=run_fit)
    listing = sub.add_parser("list", help="the prototype dictionary")
    listing.set_defaults(func=run_list)
    for p in (fit, listing):
        p.add_argument("--store", type=Path, help="store directory (default: settings)")
        p.add_argument("--json", action="store_true", help="print the API's JSON answer")
        p.add_argument("--indent", type=int, default=None, help="pretty-print the JSON")


def open_store(store: Path | None):
    from graspdb.settings import get_settings
    from models_store.store import Store

    return Store.open(store or get_settings().store_path())


def run_fit(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from graspdb.commands.classify import GRASP_HEADER, grasp_row
    from models_store.errors import GraspdbError
    from workers.prototypes.artifacts import load_prototype_model
    from workers.prototypes.service import fit_cloud

    workspace = None if args.workspace is None else {"min": args.workspace[:3], "max": args.workspace[3:]}
    cone = None if args.approach_cone is None else {"axis": args.approach_cone[:3],
                                                    "max_angle_deg": args.approach_cone[3]}
    try:
        answer = fit_cloud(load_prototype_model(open_store(args.store)), read_cloud(args.cloud), args.viewpoint, top_k=args.top_k,
                           workspace=workspace, approach_cone=cone, seed=args.seed)
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print_json(answer, args.indent)
        return 0
    if not answer["fits"]:
        print(f"no fit: {answer['reason']}")
        return 0
    print(f"{'prototype':<20} " + GRASP_HEADER)
    for rank, fit in enumerate(answer["fits"], 1):
        print(f"{fit['prototype_id']:<20} " + grasp_row(rank, fit["grasp"]))
    return 0


def run_list(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from models_store.errors import GraspdbError
    from workers.prototypes.artifacts import load_dictionary

    try:
        d = load_dictionary(open_store(args.store))
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print_json({"prototypes": [d.describe(i) for i in range(len(d))], "preshapes": d.preshape_names,
                    "criterion": d.info["criterion"]}, args.indent)
        return 0
    print(f"{'id':<20} {'preshape':<16} {'roi':>3} {'size':>5} {'points':>6}")
    for i in range(len(d)):
        doc = d.describe(i)
        print(f"{doc['id']:<20} {doc['preshape']:<16} {doc['roi']:>3} {doc['cluster_size']:>5} {len(doc['points']):>6}")
    return 0
