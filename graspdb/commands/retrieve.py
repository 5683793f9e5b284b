"""``graspdb retrieve``: store objects locally similar to a grasp, placed in the scene ([Bohg16] §IV-D).

``graspdb retrieve CLOUD --viewpoint X,Y,Z [--positive-only] [--sample-points N] [--json]``

For the scene's top classified grasp (or each pose of ``--grasps FILE``): the retrieved
exemplars with weights and the 4×4 transforms placing their meshes in the cloud's frame, the
category distribution and, with ``--sample-points``, points of the shape distribution.
``--json`` prints exactly the ``POST /v1/shapes/retrieve`` answer; without it, a summary.
"""
from __future__ import annotations

import argparse

from graspdb.commands.classify import (
    GRASP_HEADER,
    add_scene_arguments,
    grasp_row,
    load_model,
    print_json,
    read_cloud,
    read_grasps,
)
from graspdb.defaults import DEFAULT_EXEMPLARS, DEFAULT_SAMPLE_POINTS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "retrieve", help="shape retrieval: similar store objects placed at a grasp of a point cloud",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scene_arguments(parser)
    parser.add_argument("--positive-only", action="store_true",
                        help="keep only exemplars with a positive grasp label ([Bohg16] Fig. 9)")
    parser.add_argument("--sample-points", type=int, default=DEFAULT_SAMPLE_POINTS, help="points sampled from the shape distribution")
    parser.add_argument("--max-exemplars", type=int, default=DEFAULT_EXEMPLARS, help=f"exemplars listed per grasp ({DEFAULT_EXEMPLARS})")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from graspdb.cli import CLIError
    from models_store.errors import GraspdbError
    from workers.classify.retrieval import retrieve_cloud

    try:
        answer = retrieve_cloud(load_model(args.store), read_cloud(args.cloud), args.viewpoint,
                                grasps=read_grasps(args.grasps), positive_only=args.positive_only,
                                sample_points=args.sample_points, max_exemplars=args.max_exemplars,
                                max_candidates=args.max_candidates, seed=args.seed)
    except GraspdbError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print_json(answer, args.indent)
        return 0
    for result in answer["results"]:
        print(GRASP_HEADER)
        print(grasp_row(1, result["grasp"]))
        print(f"retrieved {result['n_exemplars']} exemplars; categories: "
              + ", ".join(f"{c} {share:.2f}" for c, share in result["categories"].items()))
        for e in result["exemplars"][:10]:
            print(f"  {e['object_id']:<16} {e['category']:<10} weight {e['weight']:.2f}  label {e['label']}")
        if result["points"]:
            print(f"  {len(result['points'])} shape points sampled")
    return 0
