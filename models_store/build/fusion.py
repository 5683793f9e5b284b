"""Store stage ``fusion``: the calibrations and confidences the collaborative planner serves from.

Fitted on the store's own data ([Brook11] §IV-A/B) and written to
``<store>/fusion/calibration.json`` (plain JSON; checksummed into the manifest), next to
``resting_poses.npz`` (each model's most probable resting poses, which recognition aligns over):
``recognition`` P(correct | raw score) ([Brook11] Fig. 3), ``cluster`` and ``prototypes`` raw
score → success probability (binned logistic fits, labels from the store's labeller), and the
confidences C(r|o) of [Brook11] eq. 1 — Brier skills of ``classify``, ``prototypes`` and
``history`` (per history length k = 0…5), each measured on objects the fit has not seen — and,
planned with those, eq. 4's error model and the ``score`` model on validation objects
(:mod:`models_store.build.score`, ``score.skops``).

Which views and objects each fit uses, and why: docs/methods/fusion.md.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from models_store.build.affordance import (
    config_frame,
    fit_affordance_model,
    frame_features,
    load_affordance_dataset,
    nested_supports,
)
from models_store.build.forests import BUILD_JOBS, fit_forest
from models_store.build.profiles import FUSION_SIZES
from models_store.build.score import SAMPLES_FILE, choose_score_model, save_samples, save_score_model, score_samples
from models_store.build.views import ViewJob, map_views, observed, stored_views
from models_store.errors import StoreError
from models_store.exemplars import exemplar_table
from models_store.store import Store
from workers.affordance.com import estimate_com
from workers.affordance.model import BOOSTER_PARAMS
from workers.classify.forest import exemplar_features, positive_probability
from workers.fusion.calibration import BinnedLogistic, brier_skill, cross_fitted_skill
from workers.fusion.cluster_planner import bounding_box, propose, raw_scores, score_points
from workers.fusion.model import CALIBRATION_FILE, N_HYPOTHESES, RESTING_FILE, SCORE_FILE, STAGE
from workers.fusion.recognition import recognise, resting_transforms
from workers.fusion.representations import prototype_fits
from workers.fusion.score import FEATURE_NAMES

HISTORY_LENGTHS = tuple(range(6))


def calibration_view(job: ViewJob, i: int, view) -> tuple | None:
    """One train view's recognition (score, correct) pairs and cluster (raw score, success) pairs."""
    ctx, obs = observed(job, view)
    if obs is None:
        return None
    object_id, _, _, T_table_object = view
    matches = recognise(obs.cluster, ctx.recognition, seed=job.seed)[:N_HYPOTHESES]
    recognition = ([m.score for m in matches], [m.object_id == object_id for m in matches])
    poses, _ = propose(obs.cluster, ctx.gripper, ctx.params.table_clearance)
    scores = raw_scores(poses, score_points(obs.cluster), bounding_box(obs.cluster), ctx.gripper,
                        ctx.params.table_clearance)
    keep = scores > 0
    if not keep.any():
        return recognition, None
    success = ctx.label(object_id, T_table_object, obs.to_cloud(poses[keep]), np.random.default_rng([job.seed, 11, i]))
    return recognition, (scores[keep], success)


def calibration_samples(job: ViewJob, store: Store, limit: int, progress: bool,
                        n_jobs: int = BUILD_JOBS) -> dict[str, np.ndarray]:
    """Recognition (score, correct) and cluster (raw score, labelled success) samples (module text)."""
    train = [o["id"] for o in store.manifest["objects"] if o["split"] == "train"]
    views = list(stored_views(store, train, limit))
    runs = map_views(calibration_view, job, views, "store: fusion calibration", progress, n_jobs)
    done = [r for r in runs if r is not None]
    cluster = [c for _, c in done if c is not None]
    return {"recognition_score": np.asarray([s for (scores, _), _ in done for s in scores]),
            "recognition_correct": np.asarray([c for (_, correct), _ in done for c in correct], dtype=float),
            "cluster_raw": np.concatenate([r for r, _ in cluster]) if cluster else np.zeros(0),
            "cluster_success": np.concatenate([s for _, s in cluster]) if cluster else np.zeros(0),
            "views": len(views)}


def prototype_view(job: ViewJob, i: int, view) -> tuple | None:
    """(fit scores, labelled successes) of every prototype's fit to one validation view, as a plan fits them."""
    ctx, obs = observed(job, view)
    if obs is None:
        return None
    object_id, _, _, T_table_object = view
    fitted = prototype_fits(ctx.prototypes, obs, obs.scene(job.seed))
    if fitted is None or not len(fitted[1]):
        return None
    return fitted[1], ctx.label(object_id, T_table_object, obs.to_cloud(fitted[0]),
                                np.random.default_rng([job.seed, 15, i]))


def prototype_samples(job: ViewJob, store: Store, limit: int, progress: bool,
                      n_jobs: int = BUILD_JOBS) -> dict[str, np.ndarray]:
    """(fit score, labelled success) of every prototype's fit on stored views of validation objects (module text)."""
    validation = [o["id"] for o in store.manifest["objects"] if o["split"] == "validation"]
    views = list(stored_views(store, validation, limit))
    fits = map_views(prototype_view, job, views, "store: prototype calibration", progress, n_jobs)
    done = [(view[0], fit) for view, fit in zip(views, fits) if fit is not None]
    return {"score": np.concatenate([f[0] for _, f in done]) if done else np.zeros(0),
            "success": np.concatenate([f[1] for _, f in done]) if done else np.zeros(0),
            "object": np.array([o for o, f in done for _ in f[0]]), "views": len(views)}


def classify_confidence(store: Store, seed: int, max_rows: int) -> float:
    """Brier skill of train-object forests on the other objects' exemplars (module text)."""

    table = exemplar_table(store)
    split = table.object_split[table.object]
    rng = np.random.default_rng([seed, 12])
    train = np.flatnonzero(split == "train")
    held = np.flatnonzero(split != "train")
    train = np.sort(rng.choice(train, min(max_rows, len(train)), replace=False))
    held = np.sort(rng.choice(held, min(max_rows, len(held)), replace=False))
    X_train, X_held = exemplar_features(store, train), exemplar_features(store, held)
    skills = []
    for s in range(len(table.standoffs)):
        y = np.asarray(table.label[train, s])
        if y.min() == y.max():
            continue
        forest = fit_forest(X_train, y, random_state=seed + s, n_jobs=BUILD_JOBS)
        skills.append(brier_skill(positive_probability(forest, X_held), np.asarray(table.probability[held, s])))
    return float(np.mean(skills)) if skills else 0.0


def history_confidences(root: Path, seed: int) -> dict[str, float]:
    """Held-out Brier skill of the affordance model per history length (module text)."""

    dataset = load_affordance_dataset(root)
    order = np.random.default_rng([seed, 13]).permutation(dataset.n_configs)
    fit_on, test_on = np.sort(order[::2]), np.sort(order[1::2])
    model = fit_affordance_model(dataset, fit_on, seed, per_query=2,
                                 booster_params={**BOOSTER_PARAMS, "max_iter": 100})
    k_max = max(HISTORY_LENGTHS)
    probability = {k: [] for k in HISTORY_LENGTHS}
    outcome = {k: [] for k in HISTORY_LENGTHS}
    for c in test_on:
        frame = config_frame(dataset, int(c))
        query, supports_order = nested_supports(len(frame.success), k_max, np.random.default_rng([seed, 14, int(c)]))
        for k in HISTORY_LENGTHS:
            supports = np.where(np.arange(k_max)[None] < k, supports_order, -1)
            est = estimate_com(frame.obs.xy, frame.obs.z_top, frame.batch(supports), model.prior)
            probability[k].append(model.predict_features(frame_features(frame, query, supports, model.prior, estimate=est)))
            outcome[k].append(frame.success[query])
    return {str(k): brier_skill(np.concatenate(probability[k]), np.concatenate(outcome[k])) for k in HISTORY_LENGTHS}


def fusion_stage(root: Path, config, manifest: dict, progress: bool, n_jobs: int = BUILD_JOBS) -> dict:
    """Fit and write the fusion calibrations (a :data:`models_store.build.pipeline.Stage`).

    ``n_jobs``: processes the stored views are dealt to (1: the stage's views in this process, as
    before issue 28: bench/build_scaling.py's baseline).

    Returns the manifest's ``models.fusion`` entry: sample counts, fitted parameters
    (:func:`models_store.build.pipeline.run_stage` adds its seconds).
    """
    sizes = FUSION_SIZES.get(config.profile.name, FUSION_SIZES["small"])
    store = Store(root, manifest)
    out = root / STAGE
    out.mkdir(parents=True, exist_ok=True)
    rests = {object_id: resting_transforms(store.load_mesh(object_id), seed=config.seed) for object_id in store.object_ids}
    np.savez(out / RESTING_FILE, **rests)
    job = ViewJob(str(root), json.dumps(manifest, sort_keys=True), config.seed)
    samples = calibration_samples(job, store, sizes["views"], progress, n_jobs)
    if len(samples["recognition_score"]) < 2 or len(samples["cluster_raw"]) < 2:
        raise StoreError(f"{root}: too few calibration samples for fusion "
                         f"({len(samples['recognition_score'])} recognition, {len(samples['cluster_raw'])} cluster)")
    fits = prototype_samples(job, store, sizes["prototype_views"], progress, n_jobs)
    if len(fits["score"]) < 2:
        raise StoreError(f"{root}: too few prototype fits on validation views for the fusion calibration "
                         f"({len(fits['score'])})")
    recognition = BinnedLogistic.fit(samples["recognition_score"], samples["recognition_correct"])
    cluster = BinnedLogistic.fit(samples["cluster_raw"], samples["cluster_success"])
    prototypes = BinnedLogistic.fit(fits["score"], fits["success"])
    confidences = {"classify": classify_confidence(store, config.seed, sizes["classify_rows"]),
                   "prototypes": cross_fitted_skill(fits["score"], fits["success"], fits["object"],
                                                    random_state=config.seed),
                   "history": history_confidences(root, config.seed)}
    doc = {"recognition": recognition.to_dict(), "cluster": cluster.to_dict(), "prototypes": prototypes.to_dict(),
           "confidences": confidences}
    validation = [o["id"] for o in store.manifest["objects"] if o["split"] == "validation"]
    scored = score_samples(replace(job, doc=json.dumps(doc)), store,
                           stored_views(store, validation, sizes["score_views"]), progress, n_jobs)
    if len(np.unique(scored.group)) < 2:
        raise StoreError(f"{root}: the fusion score needs plans of at least two validation objects")
    robustness, score_model, comparison = choose_score_model(scored, config.seed)
    save_score_model(score_model, out / SCORE_FILE)
    save_samples(scored, out / SAMPLES_FILE)
    doc |= {"robustness": robustness,
            "score": {"kind": score_model.kind, "features": list(FEATURE_NAMES), "comparison": comparison,
                      "samples": int(len(scored.truth)), "scenes": int(len(np.unique(scored.scene))),
                      "mean_truth": round(float(scored.truth.mean()), 4)}}
    (out / CALIBRATION_FILE).write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return {
        "views": samples["views"],
        "recognition_samples": int(len(samples["recognition_score"])),
        "recognition_correct": int(samples["recognition_correct"].sum()),
        "cluster_samples": int(len(samples["cluster_raw"])),
        "cluster_mean_success": round(float(samples["cluster_success"].mean()), 4),
        "prototype_views": fits["views"],
        "prototype_samples": int(len(fits["score"])),
        "prototype_mean_success": round(float(fits["success"].mean()), 4),
        "confidences": confidences,
        "robustness": robustness,
        "score": {k: doc["score"][k] for k in ("kind", "samples", "scenes", "mean_truth")},
        "files": [f"{STAGE}/{CALIBRATION_FILE}", f"{STAGE}/{RESTING_FILE}", f"{STAGE}/{SCORE_FILE}",
                  f"{STAGE}/{SAMPLES_FILE}"],
    }
