"""Scene classification and shape retrieval speed (issues 3, 30).

On one noisy rendered view of a procedural object on a table (the crop the store's views keep)
and on a full 640×480 frame of the store's sensor (every return, the table in every pixel),
``classify_cloud`` end to end and per stage, against the store's served forests; then on the
crop: ``served`` (:func:`workers.classify.service.classify_cloud`, its stages timed
separately, with the exact and the z-buffer occlusion extractors and their agreement) against
``naive`` (one template, one forest call at a time, measured on ``--naive`` candidates and
scaled linearly), and retrieval latency per grasp. Prints a table, writes
``docs/results/bench_classify.md`` and ``.json``. What each path does:
docs/methods/bench.md "bench classify".

Usage: ``python bench/classify.py [--store DIR] [--candidates 1000] [--naive 25] [--seed 0] [--frame-seed 1]``
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the `graspdb` command sets it for the worker

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _report import OUT, default_store, write_report  # noqa: E402  (bench/ is on sys.path when a script runs)
from _scene import mug_frame, mug_view  # noqa: E402
from tqdm import tqdm  # noqa: E402

from models_store.store import Store  # noqa: E402
from workers.classify.candidates import sample_origins, sampled_candidates  # noqa: E402
from workers.classify.forest import positive_probability  # noqa: E402
from workers.classify.probes import probe_features  # noqa: E402
from workers.classify.retrieval import retrieve_grasp  # noqa: E402
from workers.classify.service import (  # noqa: E402
    classify_cloud,
    load_classifier,
    normals_at,
    scene_templates,
    score_scene,
    template_reach,
    within_box,
)
from workers.classify.templates import CHANNELS, extract_templates  # noqa: E402
from workers.shared.geometry import roll_matrices  # noqa: E402
from workers.shared.observation import SceneObservation  # noqa: E402
from workers.shared.scene import check_cloud, segment_scene  # noqa: E402
from workers.shared.visibility import Visibility  # noqa: E402


def scene(seed: int, full_frame: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A noisy view of a procedural mug on the table: ``(points (n, 3), viewpoint (3,))``, table frame.

    The store's crop (:func:`mug_view`), or with ``full_frame`` the whole 640×480 frame (:func:`mug_frame`).
    """
    _, view, _ = (mug_frame if full_frame else mug_view)(seed)
    return view.points.astype(np.float64), np.asarray(view.viewpoint, dtype=np.float64)


def timed(fn, repeat: int = 1):
    """(best seconds over ``repeat`` runs, the last result)."""
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def cpu_seconds(fn, repeat: int = 3) -> float:
    """Least CPU time (all threads of this process) of ``repeat`` runs: the work, less the machine's load."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


#: The stages :func:`stage_times` splits the served path into, in order (the rows of the report).
STAGES = ("cloud check", "segmentation (RANSAC + DBSCAN)", "normals at the origins", "visibility (z-buffer)",
          "base templates (batched)", "features, 8 rolls by rotated probes", "forests, 2 batched calls")


def stage_times(model, points: np.ndarray, viewpoint: np.ndarray, n: int, seed: int, repeat: int = 1):
    """Seconds of each stage of the served path (the functions ``score_sampled`` chains; best of
    ``repeat``), and its candidates."""
    t = {}
    t[STAGES[0]], (points, viewpoint) = timed(lambda: check_cloud(points, viewpoint), repeat)
    t[STAGES[1]], seg = timed(lambda: segment_scene(points, viewpoint, seed), repeat)
    index = sample_origins(seg, points, n, model.origin_voxel, np.random.default_rng([seed, 1]))
    reach = template_reach(model.spec)

    def normals():
        near = within_box(points, points[index].min(axis=0) - reach, points[index].max(axis=0) + reach)
        return normals_at(points[near], np.searchsorted(near, index), viewpoint)

    t[STAGES[2]], normal = timed(normals, repeat)
    cand = sampled_candidates(index, points[index], normal, seg.table.normal, model.standoffs, model.n_rolls)
    t[STAGES[3]], vis = timed(lambda: SceneObservation(points, viewpoint).visibility(cand.origins, reach), repeat)
    t[STAGES[4]], templates = timed(lambda: scene_templates(points, cand.origins, cand.frames, vis, model.spec), repeat)
    t[STAGES[5]], X = timed(
        lambda: probe_features(templates, model.pairs, model.n_rolls).reshape(-1, len(model.pairs) * 3), repeat)
    t[STAGES[6]], _ = timed(lambda: [positive_probability(f, X) for f in model.forests], repeat)
    return t, cand


#: The scenes of the frame section: today's crop (``--seed``), the crop of the frame's own view and the frame.
FRAME_SCENES = ("cropped", "cropped view", "frame")


def frame_rows(model, scenes: dict[str, tuple[np.ndarray, np.ndarray]], sizes: list[int], seed: int) -> dict:
    """End to end (best of 3, wall and CPU) and per stage (best of 3) of every scene × candidate count."""
    out = {}
    for name, (points, viewpoint) in scenes.items():
        for size in sizes:
            run = lambda: classify_cloud(model, points, viewpoint, top_k=10, max_candidates=size, seed=seed)  # noqa: E731
            wall, answer = timed(run, repeat=3)
            stages, _ = stage_times(model, points, viewpoint, size, seed, repeat=3)
            out[f"{name}/{size}"] = {"points": int(len(points)), "candidates": size, "end_to_end_s": wall,
                                     "end_to_end_cpu_s": cpu_seconds(run), "stages_s": stages,
                                     "top": answer["grasps"][0]["pose"]}
    return out


def frame_lines(rows: dict, before: dict | None, sizes: list[int]) -> list[str]:
    """The report's frame section: the per-stage table (this code, and ``before``'s where given)."""
    cols = [f"{scene}/{size}" for size in sizes for scene in FRAME_SCENES]
    head = [f"{c.split('/')[0]}, {c.split('/')[1]}" for c in cols]
    lines = ["| stage, ms (best of 3) | " + " | ".join(head) + " |", "|---|" + "---|" * len(cols)]
    for stage in STAGES:
        cells = []
        for c in cols:
            now = 1e3 * rows[c]["stages_s"][stage]
            was = (before or {}).get(c, {}).get("stages_s", {}).get(stage)
            cells.append(f"{now:.0f}" if was is None else f"{now:.0f} (was {1e3 * was:.0f})")
        lines.append(f"| {stage} | " + " | ".join(cells) + " |")
    cells = []
    for c in cols:
        was = (before or {}).get(c, {}).get("end_to_end_s")
        now = f"**{1e3 * rows[c]['end_to_end_s']:.0f}** ({rows[c]['end_to_end_cpu_s']:.2f} CPU s)"
        cells.append(now if was is None else f"{now} (was {1e3 * was:.0f})")
    lines.append("| `classify_cloud`, end to end | " + " | ".join(cells) + " |")
    for base in FRAME_SCENES[:2]:
        lines.append(f"| frame ÷ {base}, end to end | " + " | ".join(
            f"{rows[c]['end_to_end_s'] / rows[base + '/' + c.split('/')[1]]['end_to_end_s']:.2f}×"
            if c.startswith("frame/") else "" for c in cols) + " |")
    return lines


def naive_scores(model, points: np.ndarray, viewpoint: np.ndarray, origins: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Per-template path: every roll re-extracted alone and every grasp scored alone, ``(g, r, s)``."""
    vis = Visibility(points, viewpoint)
    rolled = np.einsum("gij,rjk->grik", frames, roll_matrices(model.n_rolls))
    out = np.empty((len(origins), model.n_rolls, len(model.forests)))
    for g in tqdm(range(len(origins)), desc="naive", unit="candidate", leave=False):
        for r in range(model.n_rolls):
            template = extract_templates(points, origins[g:g + 1], rolled[g, r][None], vis, model.spec)
            phi = probe_features(template, model.pairs, 1)[:, 0]
            for s, forest in enumerate(model.forests):
                out[g, r, s] = positive_probability(forest, phi)[0]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, default=None,
                    help="store with forests (default: the served one, else the tiny one)")
    ap.add_argument("--candidates", type=int, default=1000, help="template origins of the served path")
    ap.add_argument("--naive", type=int, default=25, help="candidates run through the naive path")
    ap.add_argument("--retrievals", type=int, default=20, help="top grasps whose retrieval is timed")
    ap.add_argument("--request", type=int, default=200, help="candidates of the default request, also timed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-seed", type=int, default=1,
                    help="seed of the full frame's scene (1: the first whose frame has 300,000+ points)")
    args = ap.parse_args()

    args.store = args.store or default_store()
    store_model = load_classifier(Store.open(args.store))
    models = {m: dataclasses.replace(store_model, spec=dataclasses.replace(store_model.spec, occlusion=m))
              for m in ("exact", "march")}
    model = models["march"]
    points, viewpoint = check_cloud(*scene(args.seed))
    n_objects = len(segment_scene(points, viewpoint, args.seed).object_points)
    n = min(args.candidates, n_objects)
    sizes_timed = sorted({n, min(args.request, n)}, reverse=True)
    classify_cloud(model, points, viewpoint, max_candidates=2, seed=args.seed)  # compile (numba caches on disk)
    served_times, served_cpu, answers = {}, {}, {}
    for m, mod in models.items():
        for size in sizes_timed:
            run = lambda: classify_cloud(mod, points, viewpoint, top_k=10, max_candidates=size, seed=args.seed)  # noqa: E731
            served_times[m, size], answers[m, size] = timed(run, repeat=3)
            served_cpu[m, size] = cpu_seconds(run)
    t_served, answer = served_times["march", n], answers["march", n]
    stages, cand = stage_times(model, points, viewpoint, n, args.seed)
    frame_points, frame_viewpoint = scene(args.frame_seed, full_frame=True)
    frame_sizes = [args.request, args.candidates]
    frames = frame_rows(model, {"cropped": (points, viewpoint), "cropped view": scene(args.frame_seed),
                                "frame": (frame_points, frame_viewpoint)}, frame_sizes, args.seed)
    baseline = OUT / "bench_classify_before.json"
    before = json.loads(baseline.read_text()) if baseline.exists() else None
    answers_file = OUT / "bench_classify_answers.json"
    answers = json.loads(answers_file.read_text()) if answers_file.exists() else None

    vis = Visibility(points, viewpoint)
    templates = {m: scene_templates(points, cand.origins, cand.frames, vis, mod.spec) for m, mod in models.items()}
    channel_agreement = {name: float(np.mean(np.abs(templates["march"][:, k] - templates["exact"][:, k])
                                             <= model.spec.cell_size / 2 + 1e-6)) for k, name in enumerate(CHANNELS)}
    scores = {m: score_scene(mod, SceneObservation.checked(points, viewpoint, args.seed), max_candidates=n)
              for m, mod in models.items()}
    p_gap = np.abs(scores["march"].probability - scores["exact"].probability)
    top_overlap = len(set(scores["march"].ranked()[:10]) & set(scores["exact"].ranked()[:10]))

    scored = scores["march"]
    g, r, s = n, model.n_rolls, len(model.standoffs)
    # the forests' vote share on the (candidate, roll, stand-off) grid; NaN where the guarded stop
    # left the grasp unreachable (served answers drop those)
    served = np.full((g * r, s), np.nan)
    served[scored.feature_row, scored.standoff] = scored.forest_probability
    served = served.reshape(g, r, s)
    k = min(args.naive, n)
    t_naive_k, naive = timed(lambda: naive_scores(model, points, viewpoint, cand.origins[:k], cand.frames[:k]))
    t_naive = t_naive_k * n / k
    gap = np.abs(naive - served[:k])[np.isfinite(served[:k])]

    order = scored.ranked()[: args.retrievals]
    lat = {}
    for pts in (0, 1000):
        times = [timed(lambda: retrieve_grasp(model, scored, int(i), sample_points=pts))[0] for i in order]
        lat[pts] = 1e3 * np.asarray(times)
    sizes = [retrieve_grasp(model, scored, int(i), max_exemplars=0)["n_exemplars"] for i in order]

    result = {
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "load_average": os.getloadavg()[0],
        "store": str(args.store), "store_profile": model.store.manifest["profile"],
        "store_training_rows": model.leaves[0].rows.shape[1],
        "points": int(len(points)), "object_points": int(n_objects),
        "candidates": n, "grasps": n * r * s,
        "served_s": t_served, "served_ms_per_grasp": 1e3 * t_served / (n * r * s),
        "served_s_by_method_and_candidates": {f"{m}/{size}": v for (m, size), v in served_times.items()},
        "served_cpu_s_by_method_and_candidates": {f"{m}/{size}": v for (m, size), v in served_cpu.items()},
        "march_vs_exact_cells_within_half_cell": channel_agreement,
        "march_vs_exact_probability_gap": {"mean": float(p_gap.mean()), "max": float(p_gap.max())},
        "march_vs_exact_top10_overlap": top_overlap,
        "stages_s": stages,
        "naive_candidates_measured": k, "naive_measured_s": t_naive_k, "naive_scaled_s": t_naive,
        "speedup": t_naive / t_served,
        "naive_vs_served_abs_probability_gap": {"mean": float(gap.mean()), "max": float(gap.max())},
        "retrieval_ms": {str(p): {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))} for p, v in lat.items()},
        "retrieved_set_size": {"median": float(np.median(sizes)), "max": int(np.max(sizes))},
        "top_score": answer["grasps"][0]["score"],
        "frame_seed": args.frame_seed, "frame_points": int(len(frame_points)),
        "frames": frames,
    }
    lines = [
        "# Scene classification and retrieval speed",
        "",
        f"`python bench/classify.py` on {result['machine']} (2 cores, 1-min load average {result['load_average']:.1f} at the "
        f"end; ratios measured in one run), a `{result['store_profile']}` store "
        f"({result['store_training_rows']} training exemplars a forest). Scene: one noisy rendered view of a procedural "
        f"mug on a table, {result['points']} points ({n_objects} on the object). Served times are the best of 3 runs; "
        f"the best grasp's score is {result['top_score']:.2f}.",
        "",
        f"| path | {n} candidates × {r} rolls × {s} stand-offs = {n * r * s} grasps | per grasp | vs naive |",
        "|---|---|---|---|",
        f"| naive per-template (measured on {k} candidates, scaled ×{n / k:.0f}) | {t_naive:.1f} s | "
        f"{1e3 * t_naive / (n * r * s):.2f} ms | 1× |",
        *[f"| served (`classify_cloud`), occlusion by {'exact ray casts (previous default)' if m == 'exact' else 'z-buffer march (default)'} "
          f"| {served_times[m, n]:.2f} s | {1e3 * served_times[m, n] / (n * r * s):.3f} ms | {t_naive / served_times[m, n]:.0f}× |"
          for m in models],
        "",
        "| served, end to end | " + " | ".join(f"{size} candidates" for size in sizes_timed) + " |",
        "|---|" + "---|" * len(sizes_timed),
        *[f"| occlusion by {'exact ray casts' if m == 'exact' else 'z-buffer march'} | "
          + " | ".join(f"{served_times[m, size]:.3f} s ({served_cpu[m, size]:.2f} CPU s)" for size in sizes_timed) + " |"
          for m in models],
        "| march vs exact | " + " | ".join(f"{served_times['exact', size] / served_times['march', size]:.1f}× faster"
                                          for size in sizes_timed) + " |",
        "",
        "Wall time (best of 3) with the CPU time of this process's threads in brackets: with the machine loaded "
        "by other jobs the wall time is several times what an idle 2-core machine gives, the CPU time much less so "
        "(both cores' CPU time adds up: an idle machine's wall time is between half of it and all of it).",
        "",
        f"Same answers: on this scene ({n} candidates) the march's templates agree with the exact extractor's on "
        + ", ".join(f"{100 * v:.2f} % ({name})" for name, v in channel_agreement.items())
        + f" of cells to within half a cell; the final probabilities differ by {p_gap.mean():.4f} on average "
        f"(max {p_gap.max():.3f}) over all {len(p_gap)} reachable grasps, and {top_overlap} of the 10 best grasps are the same.",
        "",
        "## A full 640×480 frame beside the cropped scene",
        "",
        f"*cropped*: the scene above ({len(points)} points, the store's crop of the view); *frame*: the whole "
        f"640×480 frame of the store's sensor (`bench/_scene.py` `mug_frame`, seed {args.frame_seed}: "
        f"{len(frame_points)} points, the table in every pixel); *cropped view*: the store's crop of that same "
        f"view ({frames['cropped view/' + str(args.request)]['points']} points: the frame's view is nearer the mug "
        "than the cropped scene's, so its object and the table around it hold more points). In-process (`classify_cloud`), best of 3, the z-buffer march; the CPU time of the end-to-end "
        "run in brackets (machine load inflates wall time, much less CPU time). Through the API: "
        "`docs/results/service.md` § Full frames."
        + ("" if before is None else " *was*: the same split on the parent commit's code "
           "(`bench_classify_before.json`, measured by that code in the same session)."),
        "",
        *frame_lines(frames, before, frame_sizes),
        "",
        "Where a frame's per-point work went: the table plane and the clusters are fitted on the cloud "
        "thinned to one point a 4 mm voxel (`SceneParams.voxel`; the labels stay full resolution); normals "
        "and templates read only the points within a template's reach of the origins; the visibility "
        "model's z-buffer is only the window of the whole view's that sees those (same pixels, same depths).",
        "",
        *([] if answers is None else [
            f"Same answers on the evaluation scenes (`python bench/classify_answers.py`, the {answers['scenes']} scenes of "
            "`graspdb eval topgrasp` on the small store, train-split forests, recorded by the parent commit's code "
            f"and by this one): top-1 success {answers['top1_before']:.3f} before, {answers['top1_after']:.3f} after "
            f"({answers['top1_lost']} scenes' first grasp lost, {answers['top1_gained']} gained; McNemar exact "
            f"p = {answers['mcnemar_p']:.2f}), top-5 precision {answers['top5_before']:.3f} → {answers['top5_after']:.3f}; "
            f"the same first grasp (within 2 mm and 5°) in {answers['same_top_grasp']} of {answers['scenes']} scenes, "
            f"{answers['top10_overlap_mean']:.1f} of the 10 best the same on average. Only the thinned segmentation "
            "changes answers (normals, templates and the visibility window are exact): the plane tilts by ~10⁻⁴ rad "
            "and a cluster gains or loses a few edge points, which reshuffles the stratified origin draw in the other "
            "scenes (other candidates, as another seed would draw).",
            ""]),
        f"The naive path re-extracts every rolled template; the served path samples the base template at rotated "
        f"probes (nearest cell), so their probabilities differ by {gap.mean():.3f} on average (max {gap.max():.3f}) "
        f"over the {k * r * s} grasps both scored.",
        "",
        f"| retrieval per grasp (top {len(order)} grasps, S median {result['retrieved_set_size']['median']:.0f}, "
        f"max {result['retrieved_set_size']['max']} exemplars) | median | p95 |",
        "|---|---|---|",
        *[f"| {'no shape points' if p == 0 else f'{p} shape points'} | {np.median(v):.1f} ms | "
          f"{np.percentile(v, 95):.1f} ms |" for p, v in lat.items()],
    ]
    write_report("classify", lines, result)


if __name__ == "__main__":
    main()
