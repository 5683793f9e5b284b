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
from pathlib import Path

import numpy as np
from tqdm import tqdm

from models_store.build.affordance import (
    config_frame,
    fit_affordance_model,
    frame_features,
    load_affordance_dataset,
    nested_supports,
)
from models_store.build.forests import BUILD_JOBS, fit_forest
from models_store.build.labeller import GraspLabeller
from models_store.build.profiles import FUSION_SIZES
from models_store.build.score import SAMPLES_FILE, choose_score_model, save_samples, save_score_model, score_samples
from models_store.errors import InputError, StoreError
from models_store.exemplars import exemplar_table
from models_store.labels import LabelParams
from models_store.store import Store
from workers.affordance.com import estimate_com
from workers.affordance.model import BOOSTER_PARAMS
from workers.classify.forest import exemplar_features, positive_probability
from workers.fusion.calibration import BinnedLogistic, brier_skill, cross_fitted_skill
from workers.fusion.cluster_planner import bounding_box, propose, raw_scores, score_points
from workers.fusion.model import CALIBRATION_FILE, N_HYPOTHESES, RESTING_FILE, SCORE_FILE, STAGE, fusion_model
from workers.fusion.observation import observe
from workers.fusion.recognition import load_models, recognise, resting_transforms
from workers.fusion.representations import prototype_fits
from workers.fusion.score import FEATURE_NAMES
from workers.prototypes.artifacts import load_prototype_model
from workers.shared.gripper import Gripper

HISTORY_LENGTHS = tuple(range(6))


def stored_views(store: Store, object_ids: list[str], limit: int):
    """``(object_id, points (n, 3), viewpoint (3,), T_table_object (4, 4))`` of stored views, round-robin over objects."""
    per_object = []
    for object_id in object_ids:
        offsets = np.asarray(store.object_array(object_id, "view_offsets"))
        per_object.append([(object_id, v) for v in range(len(offsets) - 1)])
    order = [item for rank in range(max(map(len, per_object), default=0)) for views in per_object
             if rank < len(views) for item in [views[rank]]][:limit]
    for object_id, v in order:
        offsets = np.asarray(store.object_array(object_id, "view_offsets"))
        points = np.asarray(store.object_array(object_id, "view_points")[offsets[v]:offsets[v + 1]], dtype=np.float64)
        yield (object_id, points, np.asarray(store.object_array(object_id, "view_viewpoint")[v], dtype=np.float64),
               np.asarray(store.object_array(object_id, "view_pose")[v], dtype=np.float64))


def calibration_samples(store: Store, rests: dict[str, np.ndarray], limit: int, seed: int,
                        progress: bool) -> dict[str, np.ndarray]:
    """Recognition (score, correct) and cluster (raw score, labelled success) samples (module text)."""
    gripper = Gripper.from_dict(store.manifest["gripper"])
    params = LabelParams.from_dict(store.manifest["labeller"])
    models = load_models(store, rests, seed)
    train = [o["id"] for o in store.manifest["objects"] if o["split"] == "train"]
    rec_score, rec_correct, raw, success = [], [], [], []
    views = list(stored_views(store, train, limit))
    rng = np.random.default_rng([seed, 11])
    for object_id, points, viewpoint, T_table_object in tqdm(views, desc="store: fusion calibration", unit="view",
                                                            disable=not progress):
        try:
            obs = observe(points, viewpoint, seed)
        except InputError:
            continue  # nothing segmentable: a served request would be refused the same way
        for match in recognise(obs.cluster, models, seed=seed)[:N_HYPOTHESES]:
            rec_score.append(match.score)
            rec_correct.append(match.object_id == object_id)
        poses, _ = propose(obs.cluster, gripper, params.table_clearance)
        scores = raw_scores(poses, score_points(obs.cluster), bounding_box(obs.cluster), gripper, params.table_clearance)
        keep = scores > 0
        if keep.any():
            raw.append(scores[keep])
            success.append(label_on_mesh(store, object_id, T_table_object, obs.to_cloud(poses[keep]), gripper, params,
                                         rng))
    return {"recognition_score": np.asarray(rec_score), "recognition_correct": np.asarray(rec_correct, dtype=float),
            "cluster_raw": np.concatenate(raw) if raw else np.zeros(0),
            "cluster_success": np.concatenate(success) if success else np.zeros(0), "views": len(views)}


def label_on_mesh(store: Store, object_id: str, T_table_object: np.ndarray, poses: np.ndarray, gripper: Gripper,
                  params: LabelParams, rng: np.random.Generator) -> np.ndarray:
    """Robust success probability ``(m,)`` of hand poses ``(m, 4, 4)`` (view frame) on the full mesh in its resting pose."""
    mesh = store.load_mesh(object_id)
    mesh.apply_transform(T_table_object)
    probability, _, _ = GraspLabeller(mesh, gripper, params, nthreads=1).label(poses, rng)
    return probability


def prototype_samples(store: Store, limit: int, seed: int, progress: bool) -> dict[str, np.ndarray]:
    """(fit score, labelled success) of every prototype's fit on stored views of validation objects (module text)."""

    prototypes = load_prototype_model(store)
    gripper = Gripper.from_dict(store.manifest["gripper"])
    params = LabelParams.from_dict(store.manifest["labeller"])
    validation = [o["id"] for o in store.manifest["objects"] if o["split"] == "validation"]
    rng = np.random.default_rng([seed, 15])
    score, success, objects = [], [], []
    views = list(stored_views(store, validation, limit))
    for object_id, points, viewpoint, T_table_object in tqdm(views, desc="store: prototype calibration", unit="view",
                                                            disable=not progress):
        try:
            obs = observe(points, viewpoint, seed)
        except InputError:
            continue
        fitted = prototype_fits(prototypes, obs, obs.scene(seed))  # as a plan fits them
        if fitted is None or not len(fitted[1]):
            continue
        score.append(fitted[1])
        success.append(label_on_mesh(store, object_id, T_table_object, obs.to_cloud(fitted[0]), gripper, params, rng))
        objects += [object_id] * len(fitted[1])
    return {"score": np.concatenate(score) if score else np.zeros(0),
            "success": np.concatenate(success) if success else np.zeros(0), "object": np.array(objects),
            "views": len(views)}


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


def fusion_stage(root: Path, config, manifest: dict, progress: bool) -> dict:
    """Fit and write the fusion calibrations (a :data:`models_store.build.pipeline.Stage`).

    Returns the manifest's ``models.fusion`` entry: sample counts, fitted parameters
    (:func:`models_store.build.pipeline.run_stage` adds its seconds).
    """
    sizes = FUSION_SIZES.get(config.profile.name, FUSION_SIZES["small"])
    store = Store(root, manifest)
    out = root / STAGE
    out.mkdir(parents=True, exist_ok=True)
    rests = {object_id: resting_transforms(store.load_mesh(object_id), seed=config.seed) for object_id in store.object_ids}
    np.savez(out / RESTING_FILE, **rests)
    samples = calibration_samples(store, rests, sizes["views"], config.seed, progress)
    if len(samples["recognition_score"]) < 2 or len(samples["cluster_raw"]) < 2:
        raise StoreError(f"{root}: too few calibration samples for fusion "
                         f"({len(samples['recognition_score'])} recognition, {len(samples['cluster_raw'])} cluster)")
    fits = prototype_samples(store, sizes["prototype_views"], config.seed, progress)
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
    gripper, params = Gripper.from_dict(store.manifest["gripper"]), LabelParams.from_dict(store.manifest["labeller"])
    rng = np.random.default_rng([config.seed, 16])

    def label(object_id: str, T_table_object: np.ndarray, poses: np.ndarray) -> np.ndarray:
        return label_on_mesh(store, object_id, T_table_object, poses, gripper, params, rng)

    scored = score_samples(fusion_model(store, doc, None), stored_views(store, validation, sizes["score_views"]),
                           label, config.seed, progress)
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
