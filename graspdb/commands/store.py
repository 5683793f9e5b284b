"""``graspdb store build|info|verify|grasps``: build, inspect and check a grasp-database store."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from graspdb.cli import CLIError
from graspdb.settings import REPO_ROOT, get_settings
from models_store.build.profiles import PROFILES


def _store_dir(arg: str | None, profile: str | None = None) -> Path:
    """``arg``, else ``$GRASPDB_STORE``, else ``models_store/data/<profile>``."""
    return Path(arg) if arg else get_settings().store_path(profile)


def cmd_build(args: argparse.Namespace) -> int:
    from models_store.build.pipeline import build_store

    out = _store_dir(args.out, args.profile)
    run_objects = None
    if args.cluster:
        from models_store.build.cluster_build import cluster_runner

        url = get_settings().redis_url
        run_objects = cluster_runner(redis_url=url, local_workers=args.workers if args.workers is not None else
                                     (0 if url else 1), meshes_dir=args.meshes)
    build_store(out, args.profile, gripper=args.gripper, meshes_dir=args.meshes,
                workers=args.workers if args.workers is not None else 1, progress=not args.quiet,
                run_objects=run_objects)
    print(f"store built: {out}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from models_store.store import Store

    summary = Store.open(_store_dir(args.dir), verify=False).summary()
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        print()
        return 0
    for key in ("path", "profile", "format_version", "objects", "categories", "sets", "splits", "views",
                "templates", "grasps", "positive_fraction", "set_positive_fraction", "feature_dim", "standoffs", "models"):
        print(f"{key:>18}: {summary[key]}")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from models_store.store import verify_store

    path = _store_dir(args.dir)
    problems = verify_store(path)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"store {path}: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    print(f"store {path}: ok")
    return 0


def cmd_grasps(args: argparse.Namespace) -> int:
    import numpy as np

    from models_store.store import Store

    store = Store.open(_store_dir(args.store), verify=False)
    try:
        store.object(args.object_id)
    except KeyError:
        raise CLIError(f"unknown object {args.object_id!r}; `graspdb store info` lists them") from None
    matrix = store.object_array(args.object_id, "grasp_matrix").reshape(-1, 4, 4)
    probability = store.object_array(args.object_id, "grasp_probability").reshape(-1)
    label = store.object_array(args.object_id, "grasp_label").reshape(-1)
    depth = store.object_array(args.object_id, "grasp_depth").reshape(-1)
    # the resting pose (T_table_object, table plane z = 0) of the view each grasp was labelled in
    per_template = label.size // len(store.object_array(args.object_id, "template_view"))
    view = np.repeat(store.object_array(args.object_id, "template_view"), per_template)
    rest = store.object_array(args.object_id, "view_pose")[view]
    doc = {
        "object_id": args.object_id,
        "mesh": str(store.mesh_path(args.object_id).resolve()),
        "frame": "object",
        "grasps": [
            {"matrix": m.astype(float).round(6).tolist(), "probability": round(float(p), 4), "label": int(lab),
             "depth": round(float(d), 6) if np.isfinite(d) else None, "rest_pose": r.astype(float).round(6).tolist()}
            for m, p, lab, d, r in zip(matrix, probability, label, depth, rest)
        ],
    }
    if args.json:
        json.dump(doc, sys.stdout)
        print()
    else:
        print(f"{args.object_id}: {len(label)} grasps, {int(label.sum())} positive; mesh {doc['mesh']}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from models_store.build.report import write_report
    from models_store.store import Store

    md = write_report(Store.open(_store_dir(args.dir)), Path(args.out), compare=args.compare)
    print(f"wrote {md} and {md.with_name('store_grasps.png')}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("store", help="build, inspect and verify the grasp-database store")
    sub = parser.add_subparsers(dest="store_command", required=True)

    p = sub.add_parser("build", help="build (or resume) a store")
    p.add_argument("--profile", default="small", choices=tuple(PROFILES))
    p.add_argument("--out", help="store directory (default: $GRASPDB_STORE or models_store/data/<profile>)")
    p.add_argument("--gripper", type=Path, help="gripper description (YAML or JSON)")
    p.add_argument("--meshes", type=Path, help="directory of extra mesh files (OBJ/STL/PLY/GLB) to add")
    p.add_argument("--workers", type=int, help="processes building objects in parallel (default 1); with --cluster, "
                                               "local `graspdb worker` processes to start (default 0 with "
                                               "GRASPDB_REDIS_URL, else 1 on an embedded Redis)")
    p.add_argument("--cluster", action="store_true",
                   help="send each object's work as a task to the Celery workers on GRASPDB_REDIS_URL "
                        "(or an embedded Redis with --workers local workers); the store directory must be "
                        "mounted where the workers run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("info", help="summary of a store")
    p.add_argument("dir", nargs="?", help="store directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("verify", help="check every file against the manifest's SHA-256 (exit 1 on a problem)")
    p.add_argument("dir", nargs="?", help="store directory")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("report", help="label statistics and a grasp picture into docs/results/")
    p.add_argument("dir", nargs="?", help="store directory")
    p.add_argument("--out", default=str(REPO_ROOT / "docs" / "results"), help="output directory")
    p.add_argument("--compare", type=Path, default=None, metavar="OLD.json",
                   help="an earlier report's store.json: adds 'before' columns")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("grasps", help="an object's database grasps: matrix (object frame), depth, rest_pose "
                                      "(T_table_object of the view it was labelled in), probability, label")
    p.add_argument("object_id")
    p.add_argument("--store", help="store directory")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_grasps)
