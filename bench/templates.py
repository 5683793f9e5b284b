"""Template extraction and grasp labelling speed (issue 2, "Must show").

On one rendered view of a catalog object: the naive per-template, per-cell loop of [Bohg16]
§IV-A against :func:`workers.classify.templates.extract_templates` one at a time and batched,
with the occlusion channel by exact ray casts and by the z-buffer march (the default) and each
channel's agreement with the exact extractor; and the analytic labeller's grasps per second
(nominal and with robustness perturbations). Prints a table, writes
``docs/results/bench_templates.md`` and ``.json``. Details: docs/methods/bench.md
"bench templates".

Usage: ``python bench/templates.py [--naive N] [--templates N]``
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import numpy as np
from _report import write_report  # bench/ is on sys.path when a script runs
from _scene import mug_view
from scipy.spatial import cKDTree

from models_store.build.labeller import GraspLabeller
from models_store.labels import LabelParams
from workers.classify.templates import (
    CHANNELS,
    TemplateSpec,
    extract_templates,
    occlusion_channel,
    point_grid,
    surface_channel,
)
from workers.shared.geometry import frames_from_normals, grasp_poses
from workers.shared.gripper import Gripper
from workers.shared.normals import estimate_normals
from workers.shared.visibility import Visibility


def naive_template(points, tree, origin, frame, vis: Visibility, spec: TemplateSpec) -> np.ndarray:
    """One template, cell by cell, with a sampled march for the occlusion channel."""
    c, h, cs = spec.cells, spec.height, spec.cell_size
    normal = -frame[:, 2]
    near = points[tree.query_ball_point(origin, float(np.hypot(spec.diameter / 2, h)))]
    local = (near - origin) @ frame
    out = np.zeros((3, c, c), dtype=np.float32)
    ts = np.arange(h, -h - 1e-12, -cs / 2)
    disk = spec.disk()
    centres = spec.cell_centres()
    for row in range(c):
        for col in range(c):
            if not disk[row, col]:
                out[:, row, col] = (-h, -h, 0.0)
                continue
            u, v = centres[row, col]
            inside = (np.abs(local[:, 0] - u) <= cs / 2) & (np.abs(local[:, 1] - v) <= cs / 2) & (np.abs(local[:, 2]) <= h)
            surface = float(np.max(-local[inside, 2])) if inside.any() else -h
            line = origin + u * frame[:, 0] + v * frame[:, 1] + ts[:, None] * normal
            hidden = np.flatnonzero(vis.hidden(line))
            occlusion = float(ts[hidden[0]]) if len(hidden) else -h
            free = spec.free_value if (surface <= -h and occlusion <= -h) else 0.0
            out[:, row, col] = (surface, occlusion, free)
    return out


def timed(fn, repeat: int = 1) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--naive", type=int, default=5, help="templates extracted by the naive loop")
    ap.add_argument("--templates", type=int, default=400, help="templates extracted by the vectorised paths")
    ap.add_argument("--grasps", type=int, default=4000, help="grasps labelled")
    args = ap.parse_args()

    mesh, view, rng = mug_view(0)
    points = view.points.astype(np.float64)
    normals = estimate_normals(points, view.viewpoint)
    idx = rng.choice(np.flatnonzero(view.object_mask), size=args.templates, replace=True)
    origins, frames = points[idx], frames_from_normals(normals[idx])
    spec = TemplateSpec()
    exact = dataclasses.replace(spec, occlusion="exact")
    t_vis = timed(lambda: Visibility(points, view.viewpoint), repeat=3)
    vis = Visibility(points, view.viewpoint)
    tree = cKDTree(points)
    grid = point_grid(points, spec)
    extract_templates(points, origins[:2], frames[:2], vis, spec, grid)  # compile (numba caches on disk)

    t_naive = timed(lambda: [naive_template(points, tree, origins[i], frames[i], vis, spec) for i in range(args.naive)])
    n_single = min(args.templates, 100)
    t_single = timed(lambda: [extract_templates(points, origins[i:i + 1], frames[i:i + 1], vis, spec, grid) for i in range(n_single)], 2)
    t_exact = timed(lambda: extract_templates(points, origins, frames, vis, exact, grid), 3)
    t_batch = timed(lambda: extract_templates(points, origins, frames, vis, spec, grid), 3)
    t_surface = timed(lambda: surface_channel(points, origins, frames, spec, grid), 3)
    t_occlusion_exact = timed(lambda: occlusion_channel(origins, frames, vis, exact), 3)
    t_occlusion = timed(lambda: occlusion_channel(origins, frames, vis, spec), 3)
    # the naive and compiled paths compute the same channels: report how closely they agree
    a = np.stack([naive_template(points, tree, origins[i], frames[i], vis, spec) for i in range(2)])
    b = extract_templates(points, origins[:2], frames[:2], vis, exact, grid)
    agree = float(np.mean(np.abs(a - b) <= spec.cell_size / 2 + 1e-6))
    reference = extract_templates(points, origins, frames, vis, exact, grid)
    marched = extract_templates(points, origins, frames, vis, spec, grid)
    channel_agreement = {name: float(np.mean(np.abs(marched[:, k] - reference[:, k]) <= spec.cell_size / 2 + 1e-6))
                         for k, name in enumerate(CHANNELS)}

    gripper = Gripper()
    labeller = GraspLabeller(mesh, gripper, LabelParams())
    n_pts = max(1, args.grasps // 16)
    poses = grasp_poses(origins[:n_pts], frames[:n_pts], np.array([0.008, 0.020]), 8).reshape(-1, 4, 4)
    t_eval = timed(lambda: labeller.evaluate(poses), 2)
    t_label = timed(lambda: labeller.label(poses, np.random.default_rng(1)), 1)

    per = {
        "naive_ms_per_template": 1e3 * t_naive / args.naive,
        "single_ms_per_template": 1e3 * t_single / n_single,
        "batched_exact_ms_per_template": 1e3 * t_exact / args.templates,
        "batched_march_ms_per_template": 1e3 * t_batch / args.templates,
    }
    result = {
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "load_average": os.getloadavg()[0],
        "points_in_view": int(len(points)),
        "visibility_build_ms": 1e3 * t_vis,
        **per,
        "batched_surface_ms_per_template": 1e3 * t_surface / args.templates,
        "batched_occlusion_exact_ms_per_template": 1e3 * t_occlusion_exact / args.templates,
        "batched_occlusion_march_ms_per_template": 1e3 * t_occlusion / args.templates,
        "speedup_batched_vs_naive": per["naive_ms_per_template"] / per["batched_march_ms_per_template"],
        "speedup_exact_vs_naive": per["naive_ms_per_template"] / per["batched_exact_ms_per_template"],
        "speedup_single_vs_naive": per["naive_ms_per_template"] / per["single_ms_per_template"],
        "naive_vs_exact_cells_within_half_cell": agree,
        "march_vs_exact_cells_within_half_cell": channel_agreement,
        "march_step_m": spec.march_step,
        "labeller_faces": int(len(mesh.faces)),
        "labeller_grasps": int(len(poses)),
        "labeller_nominal_grasps_per_s": len(poses) / t_eval,
        "labeller_robust_grasps_per_s": len(poses) / t_label,
        "labeller_perturbations": LabelParams().n_perturbations,
    }
    rows = [
        ("naive per-template loop", f"{per['naive_ms_per_template']:.1f} ms", "1×"),
        ("compiled, one template a call (march)", f"{per['single_ms_per_template']:.2f} ms",
         f"{result['speedup_single_vs_naive']:.0f}×"),
        (f"compiled, batch of {args.templates}, exact ray casts (reference; the previous default)",
         f"{per['batched_exact_ms_per_template']:.3f} ms", f"{result['speedup_exact_vs_naive']:.0f}×"),
        (f"compiled, batch of {args.templates}, z-buffer march (default)",
         f"{per['batched_march_ms_per_template']:.3f} ms", f"{result['speedup_batched_vs_naive']:.0f}×"),
    ]
    lines = [
        "# Template extraction and labelling speed",
        "",
        f"`python bench/templates.py` on {result['machine']}, 2 cores (1-min load average {result['load_average']:.1f} at "
        "the end: other jobs on the machine move the absolute times, the ratios are measured in one run); one rendered "
        "view of a procedural mug "
        f"({result['points_in_view']} points, object + table), templates 48×48, D = 0.12 m. "
        "Times are the best of repeated runs in one process; the visibility (z-buffer) build, "
        f"{result['visibility_build_ms']:.1f} ms, is paid once per view and excluded from the per-template times.",
        "",
        "| extractor | per template | vs naive |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c} |" for a, b, c in rows],
        "",
        f"[Bohg16] quotes ~80 ms per template unoptimised. The naive loop and the exact extractor agree on "
        f"{100 * agree:.1f} % of cells to within half a cell (they differ where the marched samples straddle the "
        "shadow boundary, which the ray cast locates exactly).",
        "",
        f"Where the batched time goes: surface channel {result['batched_surface_ms_per_template']:.2f} ms (a voxel "
        "grid and one compiled loop over the points within reach of each origin, both cores); occlusion channel "
        f"{result['batched_occlusion_exact_ms_per_template']:.2f} ms by exact ray casts (open3d, one ray per disk cell "
        "against the range surface with its shadow-wall slivers), "
        f"{result['batched_occlusion_march_ms_per_template']:.2f} ms by the z-buffer march "
        f"(steps of {1e3 * spec.march_step:.1f} mm, then {spec.march_bisections} bisections; the range surface's "
        "triangles evaluated as inverse-depth planes over the image).",
        "",
        f"| channel | march vs exact: cells within half a cell ({args.templates} templates) |",
        "|---|---|",
        *[f"| {name} | {100 * v:.2f} % |" for name, v in channel_agreement.items()],
        "",
        "The march misses a crossing pair closer together along a line than one step: lines that graze the noisy "
        "table or a silhouette enter and leave hidden space within a millimetre or two. The issue's goal of ≥ 160× "
        f"the naive loop is {'met' if result['speedup_batched_vs_naive'] >= 160 else 'not met'} here.",
        "",
        "| labeller | grasps/s |",
        "|---|---|",
        f"| nominal (collision, contacts, friction cone, wrench) | {result['labeller_nominal_grasps_per_s']:.0f} |",
        f"| robust label (nominal + {result['labeller_perturbations']} perturbations) | {result['labeller_robust_grasps_per_s']:.0f} |",
        "",
        f"Labeller on a {result['labeller_faces']}-face mesh, {result['labeller_grasps']} grasps.",
    ]
    write_report("templates", lines, result)


if __name__ == "__main__":
    main()
