"""MuJoCo grasp-trial speed (issue 27, "Must show": < 0.5 s a trial on 2 cores).

For the first object of every category of the store: the coacd decomposition of its mesh with
the store settings (:data:`models_store.build.physics.DECOMPOSITION`, not the cache), the
compilation of its trial model, and ``--trials`` of its executable store grasps (drawn with
``--seed``) run by :class:`models_store.build.physics.GraspTrial` in their views' resting
poses, each timed (one thread; MuJoCo steps on one core).

Usage: ``python bench/physics.py [--store DIR] [--trials N] [--seed S]`` (default store: the
settings', else the tiny one). Writes ``docs/results/bench_physics.md`` / ``.json``.
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from collections import Counter

import numpy as np
from _report import default_store, write_report  # bench/ is on sys.path when a script runs

from models_store.build.physics import DECOMPOSITION, GraspTrial, TrialParams, decompose
from models_store.labels import LabelParams
from models_store.store import Store
from workers.shared.gripper import Gripper


def bench_object(store: Store, object_id: str, trials: int, rng: np.random.Generator) -> dict:
    """Decomposition, compile and trial times (seconds) of one object, and its trials' outcomes."""
    mesh = store.load_mesh(object_id)
    t0 = time.perf_counter()
    parts = decompose(mesh, DECOMPOSITION)
    decomposition = time.perf_counter() - t0
    gripper = Gripper.from_dict(store.manifest["gripper"])
    params = TrialParams.of(LabelParams.from_dict(store.manifest["labeller"]))
    depth = np.asarray(store.object_array(object_id, "grasp_depth"))
    matrix = store.object_array(object_id, "grasp_matrix")
    view = store.object_array(object_id, "template_view")
    poses = store.object_array(object_id, "view_pose")
    executable = np.argwhere(np.isfinite(depth))
    picked = executable[rng.choice(len(executable), min(trials, len(executable)), replace=False)]
    models: dict[int, GraspTrial] = {}
    compile_times, trial_times, outcomes = [], [], Counter()
    for ix in map(tuple, picked):
        v = int(view[ix[0]])
        if v not in models:
            t0 = time.perf_counter()
            models[v] = GraspTrial(mesh, parts, np.asarray(poses[v], dtype=np.float64), gripper, params)
            compile_times.append(time.perf_counter() - t0)
        result = models[v](np.asarray(matrix[ix], dtype=np.float64), float(depth[ix]))
        trial_times.append(result.wall_time)
        outcomes[result.outcome] += 1
    return {"object_id": object_id, "faces": int(len(mesh.faces)), "parts": len(parts),
            "decomposition_s": decomposition, "compile_s": float(np.mean(compile_times)),
            "trial_mean_s": float(np.mean(trial_times)), "trial_p95_s": float(np.percentile(trial_times, 95)),
            "trials": len(trial_times), "outcomes": dict(outcomes)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", default=None)
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    store = Store.open(args.store or default_store())
    rng = np.random.default_rng(args.seed)
    firsts = {}
    for object_id in store.object_ids:
        firsts.setdefault(store.object(object_id)["category"], object_id)
    rows = [bench_object(store, object_id, args.trials, rng) for object_id in firsts.values()]
    every = np.array([r["trial_mean_s"] for r in rows])
    decomposition = np.array([r["decomposition_s"] for r in rows])
    lines = [
        "# MuJoCo grasp-trial speed",
        "",
        f"Store `{store.path}` (profile `{store.manifest['profile']}`); {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores (shared); one object per category, {args.trials} executable store grasps each "
        f"(seed {args.seed}). coacd settings {DECOMPOSITION}. Command: `python bench/physics.py`.",
        "",
        "| object | faces | convex parts | decomposition s | model compile s | trial mean s | trial p95 s | outcomes |",
        "|---|---|---|---|---|---|---|---|",
        *(f"| {r['object_id']} | {r['faces']} | {r['parts']} | {r['decomposition_s']:.1f} | {r['compile_s']:.3f} | "
          f"{r['trial_mean_s']:.3f} | {r['trial_p95_s']:.3f} | {r['outcomes']} |" for r in rows),
        "",
        f"A trial takes {every.mean():.3f} s on average over the categories (the slowest category "
        f"{every.max():.3f} s; target < 0.5 s); a decomposition {decomposition.mean():.1f} s on average "
        f"({decomposition.max():.1f} s the slowest), once per object and cached.",
    ]
    write_report("physics", lines, {"store": str(store.path), "trials": args.trials, "seed": args.seed,
                                    "decomposition": DECOMPOSITION, "objects": rows})


if __name__ == "__main__":
    main()
