"""The fitted affordance model: k = 0 shape prior vs k = 5 conditioning, save/load, refusals."""
from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from models_store.build.affordance import config_frame, frame_features, nested_supports
from models_store.errors import StoreError
from workers.affordance.features import Observation
from workers.affordance.history import History
from workers.affordance.model import VARIANTS, AffordanceModel, n_columns


def held_out_auroc(model, dataset, configs, k: int) -> float:
    """AUROC over every attempt of ``configs`` as query with k earlier supports."""
    scores, labels = [], []
    for c in configs:
        frame = config_frame(dataset, c)
        query, order = nested_supports(len(frame.success), 5, np.random.default_rng(c))
        supports = np.where(np.arange(5)[None] < k, order, -1)
        X = frame_features(frame, query, supports, model.prior)
        scores.append(model.predict_features(X))
        labels.append(frame.success[query])
    return roc_auc_score(np.concatenate(labels), np.concatenate(scores))


def test_five_attempts_beat_the_shape_prior_on_an_unseen_shape(affordance_model, suction_dataset,
                                                               held_out_configs):
    k0 = held_out_auroc(affordance_model, suction_dataset, held_out_configs, 0)
    k5 = held_out_auroc(affordance_model, suction_dataset, held_out_configs, 5)
    assert k5 > 0.85 and k5 > k0 + 0.15


def test_at_k_zero_the_prediction_is_the_shape_prior_alone(affordance_model, suction_dataset,
                                                           held_out_configs):
    # the T's configurations look the same from above: without history the maps must agree
    maps = []
    for c in held_out_configs[:3]:
        obs = Observation(suction_dataset.shape(c).top_points())
        maps.append(affordance_model.predict(obs, History.empty(), obs.xy))
    np.testing.assert_array_equal(maps[0], maps[1])
    np.testing.assert_array_equal(maps[0], maps[2])


def test_lifts_over_a_heavy_cell_move_the_map_to_its_centre_of_mass(affordance_model,
                                                                    suction_dataset,
                                                                    held_out_configs):
    two_cell = [c for c in held_out_configs if suction_dataset.config_filled[c].sum() == 2]
    c = two_cell[0]
    frame = config_frame(suction_dataset, c)
    held = np.flatnonzero(frame.success)[:3]
    failed = np.flatnonzero(~frame.success)[:2]
    pick = np.concatenate([held, failed])
    history = History(frame.position[pick], frame.force[pick], frame.torque[pick],
                      frame.success[pick])
    com = suction_dataset.config_com[c, :2]
    obs = frame.obs
    distance = np.linalg.norm(obs.xy - com, axis=1)
    near, far = obs.xy[distance < 0.01], obs.xy[(distance > 0.04) & obs.graspable()]
    assert len(near) and len(far)
    p_near, p_far = (affordance_model.predict(obs, history, q).mean() for q in (near, far))
    assert p_near > 0.5 > 0.2 > p_far


def test_variants_use_their_leading_feature_columns():
    assert n_columns("baseline") < n_columns("image") < n_columns("force_torque")
    assert VARIANTS["force_torque"][:2] == VARIANTS["image"]


def test_saved_model_loads_back_with_identical_predictions(affordance_model, suction_dataset,
                                                           tmp_path):
    affordance_model.save(tmp_path)
    loaded = AffordanceModel.load(tmp_path)
    obs = Observation(suction_dataset.shape(5).top_points())
    frame = config_frame(suction_dataset, 5)
    history = History(frame.position[:4], frame.force[:4], frame.torque[:4], frame.success[:4])
    np.testing.assert_array_equal(loaded.predict(obs, history, obs.xy),
                                  affordance_model.predict(obs, history, obs.xy))
    assert loaded.prior == affordance_model.prior


def test_load_refuses_another_format_and_a_missing_model(affordance_model, tmp_path):
    affordance_model.save(tmp_path)
    meta = json.loads((tmp_path / "model.json").read_text())
    (tmp_path / "model.json").write_text(json.dumps({**meta, "format": "something-else"}))
    with pytest.raises(StoreError, match="not a graspdb-affordance-1 model"):
        AffordanceModel.load(tmp_path)
    with pytest.raises(StoreError, match="unreadable"):
        AffordanceModel.load(tmp_path / "nowhere")
