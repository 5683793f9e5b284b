"""Collaborative planning speed (issue 10): plan time per object and the regression evaluator.

On one new noisy rendered view of each of ``--objects`` store objects: the wall time of
:func:`workers.fusion.planner.plan_cloud` with the default and with every representation, its
phases timed apart (segmentation, recognition, classify, prototype fit, the fusion of [Brook11]
eq. 1); recognition with and without the prune; and the eq. 2–3 regression over stored grasps
against explicit labelling on the full mesh (time per grasp, Pearson r, mean absolute
difference). Prints a table, writes ``docs/results/bench_fusion.md`` and ``.json``. Details and
the paper's figure: docs/methods/bench.md "bench fusion".

Usage: ``python bench/fusion.py [--store DIR] [--objects 20] [--seed 0]``
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from _report import write_report  # bench/ is on sys.path when a script runs
from tqdm import tqdm

from graspdb.evals._common import rendered_scenes
from graspdb.settings import Settings
from models_store.errors import InputError
from models_store.store import Store
from workers.fusion.fusion import fuse
from workers.fusion.model import load_fusion_model
from workers.fusion.observation import observe
from workers.fusion.planner import plan_cloud
from workers.fusion.recognition import recognise, register, store_pose_of, subsample
from workers.fusion.representations import BUILDERS, PlanInputs, default_names
from workers.shared.geometry import invert

NAMES = ["cluster", "recognition", "classify", "prototypes"]


def clock(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, default=Settings().store_path())
    parser.add_argument("--objects", type=int, default=20, help="store objects, one new view each (20)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    store = Store.open(args.store)
    t_load, model = clock(lambda: load_fusion_model(store))
    pairs = sum(len(m.poses) for m in model.models)
    ids = store.object_ids[:: max(1, len(store.object_ids) // args.objects)][: args.objects]
    default = default_names(model.confidences)
    rows = {k: [] for k in ("plan", "plan_every", "observe", "recognition", "unpruned", "classify",
                            "prototypes", "fusion", "candidates",
                            "regression_s", "explicit_s", "grasps")}
    agree_reg, agree_lab = [], []
    # A worker's first plan also loads the classifier and fills numba's caches: not a plan's cost.
    warm = next(rendered_scenes(store, ids[0], np.random.default_rng([args.seed, 23, len(ids)]), 1, 1, margin=0.08))
    plan_cloud(model, warm.view.points.astype(np.float64), np.asarray(warm.view.viewpoint, dtype=np.float64),
               representations=NAMES, seed=args.seed)
    for index, object_id in enumerate(tqdm(ids, desc="bench fusion", unit="obj")):
        rng = np.random.default_rng([args.seed, 23, index])
        scene = next(rendered_scenes(store, object_id, rng, 1, 1, margin=0.08))
        points, eye = scene.view.points.astype(np.float64), np.asarray(scene.view.viewpoint, dtype=np.float64)
        try:
            t_plan, _ = clock(lambda: plan_cloud(model, points, eye, seed=args.seed))
        except InputError:
            continue
        t_every, _ = clock(lambda: plan_cloud(model, points, eye, representations=NAMES, seed=args.seed))
        t_obs, obs = clock(lambda: observe(points, eye, args.seed))
        t_rec, matches = clock(lambda: recognise(obs.cluster, model.models, seed=args.seed))
        every = [(m, p) for m in model.models for p in m.poses]
        t_all, _ = clock(lambda: register(subsample(obs.cluster, args.seed), every))
        inputs = PlanInputs(obs=obs, names=NAMES, exclude=set(), seed=args.seed, _matches=matches)
        t_cls, classify = clock(lambda: BUILDERS["classify"](model, inputs))
        t_proto, prototypes = clock(lambda: BUILDERS["prototypes"](model, inputs))
        reps = BUILDERS["cluster"](model, inputs) + BUILDERS["recognition"](model, inputs) + classify + prototypes
        t_fuse, fused = clock(lambda: fuse(reps))
        poses = obs.to_cloud(fused.poses)  # the view's table frame, where the true pose is known
        grasps = model.grasps(object_id)
        view_pose = np.asarray(store.object_array(object_id, "view_pose"))
        pose_index = np.asarray(store.object_array(object_id, "view_pose_index"))
        regressor = grasps.regressor(store_pose_of(scene.T_table_object, view_pose, pose_index))
        t_reg, predicted = clock(lambda: regressor.predict(invert(scene.T_table_object) @ poses))
        t_lab, (labelled, _, _) = clock(lambda: scene.labeller.label(poses, rng))
        for key, value in (("plan", t_plan), ("plan_every", t_every), ("observe", t_obs), ("recognition", t_rec), ("unpruned", t_all),
                           ("classify", t_cls), ("prototypes", t_proto), ("fusion", t_fuse), ("candidates", len(poses)),
                           ("regression_s", t_reg), ("explicit_s", t_lab), ("grasps", len(poses))):
            rows[key].append(value)
        agree_reg.append(predicted)
        agree_lab.append(labelled)
    n = len(rows["plan"])
    reg, lab = np.concatenate(agree_reg), np.concatenate(agree_lab)
    speaks = np.isfinite(reg)  # the regression abstains far from every stored grasp
    abstained, reg, lab = int((~speaks).sum()), reg[speaks], lab[speaks]
    per_grasp_reg = sum(rows["regression_s"]) / sum(rows["grasps"])
    per_grasp_lab = sum(rows["explicit_s"]) / sum(rows["grasps"])
    mean = {k: float(np.mean(v)) for k, v in rows.items()}
    result = {
        "store": str(args.store), "profile": store.manifest["profile"], "models": len(model.models),
        "resting_pose_pairs": pairs, "objects": n, "seed": args.seed, "load_seconds": t_load,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average": os.getloadavg()[0],
        "default_representations": default, "mean_seconds": mean, "median_plan_seconds": float(np.median(rows["plan"])),
        "prune_speedup": mean["unpruned"] / mean["recognition"],
        "regression_ms_per_grasp": 1000 * per_grasp_reg, "explicit_ms_per_grasp": 1000 * per_grasp_lab,
        "regression_speedup": per_grasp_lab / per_grasp_reg,
        "agreement": {"pearson_r": float(np.corrcoef(reg, lab)[0, 1]) if reg.std() > 0 and lab.std() > 0 else None,
                      "mean_abs_difference": float(np.abs(reg - lab).mean()), "grasps": int(len(reg)),
                      "abstained": abstained},
    }
    lines = [
        "# Collaborative planning speed ([Brook11])",
        "",
        f"Store `{args.store}` (profile `{result['profile']}`): {result['models']} models, {pairs} (model, resting pose) "
        f"pairs. {n} objects, one new rendered view each; {result['machine']}; 1-min load average at the end "
        f"{result['load_average']:.1f} (the run's own process included; any other load inflates absolute times, "
        "ratios are measured in the same run). Plans are timed after one untimed warm-up plan (a worker's first "
        "also loads the classifier and fills numba's caches); each of the 20 is on a new object, between the "
        "other measurements of the loop. Command: `python bench/fusion.py`.",
        "",
        "| phase | mean seconds a plan |",
        "|---|---|",
        f"| **plan, the default request ({' + '.join(n for n in default if n != 'history')})** | **{mean['plan']:.3f}** "
        f"(median {result['median_plan_seconds']:.3f}) |",
        f"| plan with every representation ({' + '.join(NAMES)}) | {mean['plan_every']:.3f} |",
        f"| segmentation and table frame | {mean['observe']:.3f} |",
        f"| recognition: prune + coarse alignment + ICP | {mean['recognition']:.3f} |",
        f"| template classifier candidates | {mean['classify']:.3f} |",
        f"| prototype fit (every prototype annealed, [Detry13] eq. 7) | {mean['prototypes']:.3f} |",
        f"| fusion: {mean['candidates']:.0f} pooled candidates × every representation (eq. 1–4) | {mean['fusion']:.3f} |",
        "",
        "| comparison | baseline | ours | ratio |",
        "|---|---|---|---|",
        f"| recognition: ICP against every (model, pose) vs the pruned | {mean['unpruned']:.3f} s | {mean['recognition']:.3f} s "
        f"| {result['prune_speedup']:.1f}× |",
        f"| grasp evaluation on the true model: explicit labelling (labeller, 9 poses) vs regression (eq. 2–3) "
        f"| {result['explicit_ms_per_grasp']:.2f} ms/grasp | {result['regression_ms_per_grasp']:.3f} ms/grasp "
        f"| {result['regression_speedup']:.0f}× |",
        "",
        f"Agreement of the regression with explicit labelling on the same {result['agreement']['grasps']} grasps "
        f"(the {abstained} it abstains on, with no stored grasp within 2 σ, left out): "
        f"Pearson r = {result['agreement']['pearson_r'] if result['agreement']['pearson_r'] is None else round(result['agreement']['pearson_r'], 3)}, "
        f"mean |difference| = {result['agreement']['mean_abs_difference']:.3f}. [Brook11]: 3.2 s a plan on a desktop, "
        "about 100 ms a grasp for explicit GraspIt! evaluation. Goal here: under 0.3 s a plan on 2 cores.",
    ]
    write_report("fusion", lines, result)


if __name__ == "__main__":
    main()
