"""Store build throughput, local processes vs Celery workers (issue 12): ``docs/results/build_scaling.md``.

On the first ``--objects`` catalog objects of a profile, the per-object phase of
:func:`models_store.build.pipeline.build_store` (render, templates, labels) runs four ways:
``local`` with 1 and 2 processes, and ``cluster`` with 1 and 2 ``graspdb worker`` processes on
an embedded Redis (worker start-up included). Objects a minute are reported over the whole
phase and in the steady state; every way's object files must equal the first way's. Details:
docs/methods/bench.md "bench build_scaling".

Usage: ``python bench/build_scaling.py [--profile tiny] [--objects 8]``
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from _report import OUT  # bench/ is on sys.path when a script runs

from models_store.build import pipeline as build
from models_store.build.cluster_build import cluster_runner
from models_store.build.profiles import get_profile


def object_files(root: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every object file (``done.json`` included)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((root / "objects").rglob("*")) if p.is_file()}


def timed_phase(runner, todo: list) -> dict:
    """Seconds of the whole per-object phase and of its steady part (first object done → last)."""
    t0 = time.perf_counter()
    finished = [time.perf_counter() - t0 for _ in runner(todo)]
    total = time.perf_counter() - t0
    n = len(finished)
    steady = finished[-1] - finished[0] if n > 1 else float("nan")
    return {"objects": n, "seconds": total, "objects_per_min": 60.0 * n / total,
            "first_object_s": finished[0], "steady_objects_per_min": 60.0 * (n - 1) / steady if n > 1 else None}


def steady_rate(row: dict) -> str:
    rate = row["steady_objects_per_min"]
    return "–" if rate is None else f"{rate:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="tiny", help="profile whose parameters (views, grasps, seed) are used")
    ap.add_argument("--objects", type=int, default=8, help="catalog objects built by each way")
    args = ap.parse_args()

    profile = dataclasses.replace(get_profile(args.profile), n_objects=args.objects)
    config = build.BuildConfig.of(profile)
    objects = build.make_catalog(profile, None)
    ways = {
        "local, 1 process": functools.partial(build._run, workers=1),
        "local, 2 processes": functools.partial(build._run, workers=2),
        "cluster, 1 worker": cluster_runner(redis_url=None, local_workers=1, meshes_dir=None),
        "cluster, 2 workers": cluster_runner(redis_url=None, local_workers=2, meshes_dir=None),
    }
    tmp = Path(tempfile.mkdtemp(prefix="graspdb-build-scaling-"))
    loadavg = " ".join(f"{x:.2f}" for x in os.getloadavg())
    rows, reference = {}, None
    for name, runner in ways.items():
        root = tmp / name.replace(" ", "").replace(",", "-")
        root.mkdir(parents=True)
        todo = [(root, o, i, config) for i, o in enumerate(objects)]
        rows[name] = timed_phase(runner, todo)
        files = object_files(root)
        reference = reference or files
        rows[name]["identical_to_first"] = files == reference
        print(name, json.dumps(rows[name]), flush=True)
        shutil.rmtree(root)
    base = rows["local, 1 process"]["objects_per_min"]
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
              "loadavg_before": loadavg, "loadavg_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
              "profile": profile.to_dict(), "ways": rows}
    lines = [
        "# Store build scaling: local processes vs Celery workers",
        "",
        f"`python bench/build_scaling.py --profile {args.profile} --objects {args.objects}` on {result['machine']}; "
        f"load average {loadavg} before and {result['loadavg_after']} after (the run's own processes included; "
        "the 1-minute average lags); the ways ran one after another in one run. "
        f"Per-object work of the `{args.profile}` profile ({profile.n_poses} pose × {profile.views_per_pose} views × "
        f"{profile.points_per_view} template origins × {config.n_rolls} rolls × {len(config.standoffs)} stand-offs, "
        f"labels with {config.labeller.n_perturbations} perturbations) on its first {args.objects} objects; the model "
        "stages (once per build, in the building process either way) are not timed.",
        "",
        "| way | objects | seconds | objects/min | vs local, 1 process | first object done, s | steady objects/min | files identical |",
        "|---|---|---|---|---|---|---|---|",
        *[f"| {name} | {r['objects']} | {r['seconds']:.1f} | {r['objects_per_min']:.1f} | "
          f"{r['objects_per_min'] / base:.2f}× | {r['first_object_s']:.1f} | "
          f"{steady_rate(r)} | "
          f"{'yes' if r['identical_to_first'] else '**no**'} |" for name, r in rows.items()],
        "",
        "The cluster ways include their start-up (an embedded Redis, `graspdb worker` processes importing the "
        "algorithms and compiling their kernels, the catalog regenerated in each worker) in the first object's "
        "time; the steady rate is from the first object finished to the last. On this 2-core machine two "
        "processes or workers can at best double one's rate; machines with the store directory mounted and a "
        "worker on the same Redis add theirs.",
    ]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "build_scaling.md").write_text("\n".join(lines) + "\n")
    (OUT / "build_scaling.json").write_text(json.dumps(result, indent=1) + "\n")
    print("\n".join(lines))
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
