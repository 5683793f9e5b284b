"""Prototype dictionary and fit speed (issue 9, "Must show"; [Detry13] §IV).

Two measurements, each against a naive Python loop of the same maths in the same run: the
dissimilarity matrix D (eq. 4) of the store profile's part candidates as the store stage
computes it, and the fit of the whole dictionary to one rendered mug view
(:func:`workers.prototypes.service.fit_all`). The naive loops run on ``--naive-pairs`` pairs and
``--naive-poses`` poses and are extrapolated; their values are checked against the vectorised
ones. Writes ``docs/results/bench_prototypes.md`` / ``.json``. Details and the paper's figures:
docs/methods/bench.md "bench prototypes".

Usage: ``python bench/prototypes.py [--store DIR] [--naive-pairs N] [--naive-poses N]``
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from _report import default_store, write_report  # bench/ is on sys.path when a script runs
from _scene import mug_view

from models_store.build.prototypes import part_candidates
from models_store.store import Store
from workers.prototypes.artifacts import load_prototype_model
from workers.prototypes.examples import select_examples
from workers.prototypes.fit import FitParams, Objective, global_proposals, objective, prepare_snapshot, reachability
from workers.prototypes.parts import PartParams, default_rois
from workers.prototypes.service import fit_all
from workers.prototypes.similarity import Density, SimilarityParams, density, dissimilarity_matrix, perturbations
from workers.shared.gripper import Gripper
from workers.shared.observation import SceneObservation


def naive_kernel(points: np.ndarray, x: np.ndarray, p: SimilarityParams) -> float:
    """f_P(x) for one point: distances to every point, the k nearest within the cutoff."""
    d = np.sort(np.sqrt(((points - x) ** 2).sum(axis=1)))[: p.neighbours]
    d = d[d <= p.cutoff * p.kernel_sigma]
    return float(np.exp(-0.5 * (d / p.kernel_sigma) ** 2).sum())


def naive_d(P: Density, Q: Density, T: np.ndarray, p: SimilarityParams) -> float:
    """d(P, Q) (eq. 4) by loops over perturbations and samples."""
    best = 0.0
    scale = np.sqrt(len(Q.points) / len(P.points) / (P.self_overlap * Q.self_overlap))
    for Ti in T:
        total = 0.0
        for x in Q.samples:
            total += naive_kernel(P.points, Ti[:3, :3] @ x + Ti[:3, 3], p)
        best = max(best, min(1.0, scale * total / len(Q.samples)))
    return (1.0 - best) ** p.exponent


def naive_score(obj: Objective, T: np.ndarray, k: int) -> float:
    """s*·R of one pose of prototype ``k``, one point at a time (no collision shortcut, no k-d tree; the scene
    side reads the same kernel grid)."""
    stop = obj.stops(T[None], np.array([k]))
    if not stop.reachable[0]:
        return 0.0
    hand = stop.poses[0]
    table = obj.snapshot.table
    for corner in obj.corners_hand[k]:
        if (hand[:3, :3] @ corner + hand[:3, 3]) @ table.normal + table.offset < 0:
            return 0.0
    for q in obj.snapshot.collision_points:
        local = hand[:3, :3].T @ (q - hand[:3, 3])
        if any(((local >= box[0]) & (local <= box[1])).all() for box in obj.boxes_hand[k]):
            return 0.0
    if not obj.reach.allows(hand[None])[0]:
        return 0.0
    snap, sigma = obj.snapshot, obj.sim.kernel_sigma
    total, count = 0.0, 0
    for p, n in zip(obj.points[k], obj.normals[k]):
        x, normal = T[:3, :3] @ p + T[:3, 3], T[:3, :3] @ n
        if normal @ (snap.viewpoint - x) <= 0 or snap.visibility.hidden(x[None])[0]:
            continue
        d = float(np.sqrt(((snap.object_points - x) ** 2).sum(axis=1)).min())
        count += 1
        total += float(np.exp(-0.5 * (d / sigma) ** 2)) if d <= obj.sim.cutoff * sigma else 0.0
    prototype_side = total / count if count >= obj.params.min_visible else 0.0
    nominal = T @ obj.T_part_hand[k]  # the scene side: collision points inside the ROI read the grid's kernel
    kernels = []
    for q in snap.collision_points:
        local = nominal[:3, :3].T @ (q - nominal[:3, 3])
        if ((local >= obj.roi_box[k][0]) & (local <= obj.roi_box[k][1])).all():
            kernels.append(obj.grid.lookup(np.array([obj.index[k]]), *local[:, None])[0])
    return prototype_side * (float(np.mean(kernels)) if kernels else 0.0)


def bench_similarity(store: Store, args) -> dict:
    sim = SimilarityParams()
    examples = select_examples(store, int(store.manifest["build"]["profile"]["prototype_examples"]), seed=0)
    rng = np.random.default_rng(0)
    parts = part_candidates(store, examples, default_rois(Gripper.from_dict(store.manifest["gripper"])),
                            PartParams(), rng)
    dens = [density(p.points, sim, rng) for p in parts]
    preshape = np.array([examples.preshape[p.example] for p in parts])
    blocks = [np.flatnonzero(preshape == s) for s in np.unique(preshape)]
    t0, c0 = time.perf_counter(), time.process_time()
    D = [dissimilarity_matrix([dens[j] for j in b], sim, seed=int(s), n_jobs=2) for s, b in enumerate(blocks)]
    t_vec, c_vec = time.perf_counter() - t0, time.process_time() - c0
    pairs = sum(len(b) * (len(b) - 1) for b in blocks)
    T0 = perturbations(sim, np.random.default_rng(0))  # block 0's perturbations (seed 0)
    pick = np.random.default_rng(1).choice(len(blocks[0]), size=(args.naive_pairs, 2))
    c0 = time.process_time()
    naive = [naive_d(dens[blocks[0][i]], dens[blocks[0][j]], T0, sim) for i, j in pick]
    t_naive_pair = (time.process_time() - c0) / args.naive_pairs
    vec = [D[0][i, j] if i != j else 0.0 for i, j in pick]
    return {
        "candidates": len(parts), "candidates_per_preshape": [len(b) for b in blocks], "ordered_pairs": pairs,
        "perturbations": sim.n_perturbations, "samples": sim.n_samples, "neighbours": sim.neighbours,
        "vectorised_s": t_vec, "vectorised_cpu_s": c_vec, "naive_cpu_s_per_pair": t_naive_pair,
        "naive_cpu_s_extrapolated": t_naive_pair * pairs, "speedup_cpu": t_naive_pair * pairs / c_vec, "naive_pairs": args.naive_pairs,
        "max_abs_difference": float(np.max(np.abs(np.array(naive) - np.array(vec)))),
    }


def bench_fit(store: Store, args) -> dict:
    model = load_prototype_model(store)
    n = len(model.dictionary)
    _, view, _ = mug_view(0)
    params = FitParams()
    t0 = time.perf_counter()
    snap = prepare_snapshot(SceneObservation.checked(view.points, view.viewpoint), min_points=model.min_points)
    t_prep = time.perf_counter() - t0
    reach = reachability(snap.table, None, None)
    t0, c0 = time.perf_counter(), time.process_time()
    fits = fit_all(model, snap, reach, params, seed=0)
    t_fit, c_fit = time.perf_counter() - t0, time.process_time() - c0
    evaluations = sum(f.evaluations for f in fits)
    obj = objective(model, range(n), snap, reach, params, np.random.default_rng(0))
    k = np.random.default_rng(3).integers(0, n, size=args.naive_poses)
    poses = global_proposals(obj, k, np.random.default_rng(2))
    poses[: args.naive_poses // 2] = np.stack([fits[int(j)].T_cloud_part for j in k[: args.naive_poses // 2]])
    c0 = time.process_time()
    naive = np.array([naive_score(obj, T, int(j)) for T, j in zip(poses, k)])
    t_naive_pose = (time.process_time() - c0) / args.naive_poses
    vec = obj(poses, k)
    return {
        "prototypes": n, "snapshot_points": int(len(view.points)), "object_points": int(len(snap.object_points)),
        "snapshot_prep_s": t_prep, "fits_s": t_fit, "fits_cpu_s": c_fit, "evaluations": evaluations,
        "chains": params.n_chains, "steps": params.n_steps, "global_probability": params.global_probability,
        "beta": [params.beta_start, params.beta_end],
        "scores": [f.score for f in fits], "naive_cpu_s_per_pose": t_naive_pose,
        "naive_cpu_s_extrapolated": t_naive_pose * evaluations, "speedup_cpu": t_naive_pose * evaluations / c_fit,
        "naive_poses": args.naive_poses, "max_abs_difference": float(np.max(np.abs(naive - vec))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=None, help="store directory (default: the settings' store, "
                                                     "else the tiny one)")
    parser.add_argument("--naive-pairs", type=int, default=6)
    parser.add_argument("--naive-poses", type=int, default=24)
    args = parser.parse_args()
    path = args.store or default_store()
    store = Store.open(path)
    sim = bench_similarity(store, args)
    fit = bench_fit(store, args)
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
              "store": str(path), "profile": store.manifest["profile"], "similarity": sim, "fit": fit}
    lines = [
        "# Prototype dictionary and fit speed ([Detry13])",
        "",
        f"`python bench/prototypes.py` on {result['machine']} (a machine shared with other jobs: the load "
        f"average is printed because it moves these times), store profile `{result['profile']}`.",
        "",
        "Times: *wall* is what a caller waits; *CPU* is the process's CPU seconds (all threads), the fair "
        "measure on a shared machine; naive loops are timed in CPU seconds. Speed-ups are CPU against CPU.",
        "",
        "| measurement | naive Python loop (CPU) | vectorised wall | vectorised CPU | speed-up | goal (wall, 2 free cores) | [Detry13] |",
        "|---|---|---|---|---|---|---|",
        f"| similarity matrix, {sim['candidates']} candidates ({' + '.join(map(str, sim['candidates_per_preshape']))} "
        f"per preshape, {sim['ordered_pairs']} ordered pairs) | {sim['naive_cpu_s_extrapolated']:.0f} s "
        f"(extrapolated from {sim['naive_pairs']} pairs) | {sim['vectorised_s']:.2f} s | {sim['vectorised_cpu_s']:.2f} s | "
        f"{sim['speedup_cpu']:.0f}× | < 60 s: {'met' if sim['vectorised_s'] < 60 else 'not met'} on this run | 25 min (C++, 1 thread) |",
        f"| fit of {fit['prototypes']} prototypes to one snapshot ({fit['evaluations']} pose evaluations) | "
        f"{fit['naive_cpu_s_extrapolated']:.0f} s (extrapolated from {fit['naive_poses']} poses) | {fit['fits_s']:.2f} s "
        f"| {fit['fits_cpu_s']:.2f} s | {fit['speedup_cpu']:.0f}× | < 2 s: {'met' if fit['fits_s'] < 2 else 'not met'} "
        "on this run | 90 s |",
        "",
        f"Similarity: ℓ = {sim['perturbations']} perturbations (identity included) × M = {sim['samples']} "
        f"Monte-Carlo samples per pair, k = {sim['neighbours']} kernel terms; D computed within each preshape, as "
        "the store stage and the paper do; rows on 2 threads. The naive loop and the vectorised D agree to "
        f"{sim['max_abs_difference']:.1e} on the pairs both computed.",
        "",
        f"Fit: one rendered mug view ({fit['snapshot_points']} points, {fit['object_points']} on the object); "
        f"segmenting and sampling the snapshot takes {fit['snapshot_prep_s']:.2f} s once per request and is not in "
        f"the fit time. Search per prototype: {fit['chains']} chains × {fit['steps']} steps, "
        f"{fit['global_probability']:.0%} global proposals, β {fit['beta'][0]:g} → {fit['beta'][1]:g}. "
        f"Best scores: {', '.join(f'{s:.2f}' for s in fit['scores'])}. The naive objective and the "
        f"vectorised one agree to {fit['max_abs_difference']:.1e} on the poses both evaluated.",
    ]
    write_report("prototypes", lines, result)


if __name__ == "__main__":
    main()
