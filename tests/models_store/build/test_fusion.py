"""The fusion store stage: calibrations fitted into the tiny store, checksummed, no pickle."""
from __future__ import annotations

import json

import numpy as np

from models_store.build.score import KINDS
from models_store.store import Store
from workers.fusion.calibration import BinnedLogistic
from workers.fusion.model import CALIBRATION_FILE, RESTING_FILE, SCORE_FILE, STAGE, load_fusion_model, load_resting
from workers.fusion.robustness import MODES


def test_the_stage_writes_its_files_into_the_manifest_checksums(tiny_store):
    store = Store.open(tiny_store)
    info = store.manifest["models"][STAGE]
    assert {f"{STAGE}/{CALIBRATION_FILE}", f"{STAGE}/{RESTING_FILE}"} <= set(store.manifest["files"])
    assert info["recognition_samples"] >= info["recognition_correct"] > 0 and info["cluster_samples"] > 0
    assert info["prototype_samples"] >= 2 and info["prototype_views"] > 0


def test_the_prototype_calibration_is_fitted_on_labelled_fits_of_validation_views(tiny_store):
    doc = json.loads((tiny_store / STAGE / CALIBRATION_FILE).read_text())
    curve = BinnedLogistic.from_dict(doc["prototypes"])
    info = Store.open(tiny_store).manifest["models"][STAGE]
    assert sum(curve.bin_count) == info["prototype_samples"]
    ratios = [r for r in curve.bin_ratio if r is not None]
    assert all(0 <= r <= 1 for r in ratios)
    assert min(ratios) <= info["prototype_mean_success"] <= max(ratios)


def test_calibrations_are_plain_json_and_recognition_falls_with_the_distance(tiny_store):
    doc = json.loads((tiny_store / STAGE / CALIBRATION_FILE).read_text())
    rec = BinnedLogistic.from_dict(doc["recognition"])
    assert len(rec.bin_count) == 25
    p = rec.predict(np.array([0.001, 0.005, 0.02]))
    assert p[0] > p[1] > p[2]
    assert 0 <= doc["confidences"]["classify"] <= 1 and 0 <= doc["confidences"]["prototypes"] <= 1
    assert set(doc["confidences"]["history"]) == {str(k) for k in range(6)}


def test_resting_poses_put_every_model_on_the_table(tiny_store):
    store = Store.open(tiny_store)
    rests = load_resting(store)
    assert set(rests) == set(store.object_ids)
    for object_id, T in rests.items():
        v = np.asarray(store.load_mesh(object_id).vertices)
        z = np.einsum("kij,nj->kni", T[:, :3, :3], v)[..., 2] + T[:, None, 2, 3]
        np.testing.assert_allclose(z.min(axis=1), 0.0, atol=1e-9)


def test_the_score_model_and_eq_4_mode_are_chosen_by_out_of_fold_log_loss_on_validation_plans(tiny_store):
    store = Store.open(tiny_store)
    doc = json.loads((tiny_store / STAGE / CALIBRATION_FILE).read_text())
    assert f"{STAGE}/{SCORE_FILE}" in store.manifest["files"]
    comparison = doc["score"]["comparison"]
    assert set(comparison) == set(MODES) and all(set(c) == set(KINDS) for c in comparison.values())
    best = min((c["log_loss"], mode, kind) for mode, per in comparison.items() for kind, c in per.items())
    assert (doc["robustness"], doc["score"]["kind"]) == best[1:]
    # the planner serves exactly that model with that eq. 4 perturbation
    model = load_fusion_model(store)
    assert model.score_model.kind == doc["score"]["kind"] and model.robustness == doc["robustness"]
    validation = {o["id"] for o in store.manifest["objects"] if o["split"] == "validation"}
    assert doc["score"]["scenes"] <= 2 * 2 * len(validation) and doc["score"]["samples"] > 100
