"""Training rows from the suction dataset: supports, object frames, the physics prior."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models_store.build.affordance import (
    affordance_stage,
    config_frame,
    fit_physics_prior,
    load_affordance_dataset,
    nested_supports,
    random_supports,
    training_set,
    write_affordance_artifacts,
)
from models_store.build.pipeline import BuildConfig
from models_store.build.profiles import get_profile
from models_store.build.stages import STAGES
from models_store.build.suction import GRAVITY
from models_store.errors import StoreError
from workers.affordance.artifacts import load_affordance_model
from workers.affordance.features import Observation
from workers.affordance.history import History


def test_random_supports_never_use_the_query_and_cover_every_k():
    query, supports = random_supports(20, per_query=30, k_max=8, rng=np.random.default_rng(0))
    assert query.shape == (600,) and supports.shape == (600, 8)
    assert not (supports == query[:, None]).any()
    k = (supports >= 0).sum(axis=1)
    assert set(k.tolist()) == set(range(9))
    # filled slots come first, and no attempt repeats within a history
    assert all(((row >= 0)[:-1] >= (row >= 0)[1:]).all() for row in supports)
    assert all(len(set(r[r >= 0])) == (r >= 0).sum() for r in supports)


def test_nested_supports_are_a_prefix_order_without_the_query():
    query, order = nested_supports(12, k_max=5, rng=np.random.default_rng(1))
    assert query.tolist() == list(range(12)) and order.shape == (12, 5)
    assert not (order == query[:, None]).any()
    assert all(len(set(row)) == 5 for row in order)


def test_config_frame_rotates_readings_into_the_object_frame(suction_dataset):
    config = int(np.flatnonzero(suction_dataset.config_filled.sum(axis=1) == 2)[3])
    frame = config_frame(suction_dataset, config)
    held = frame.success
    assert held.any()
    mg = suction_dataset.config_mass[config] * GRAVITY
    lever = np.column_stack([frame.torque[held, 1], -frame.torque[held, 0]]) / mg
    com = (frame.position[held, :2] + lever).mean(axis=0)
    assert np.linalg.norm(com - suction_dataset.config_com[config, :2]) < 0.01


def test_physics_prior_peels_more_far_from_the_centre_of_mass(suction_dataset):
    prior = fit_physics_prior(suction_dataset, np.arange(suction_dataset.n_configs), seed=0)
    assert prior.peel_slope > 0
    assert np.exp(prior.log_fail(0.1)) > 0.8 > 0.3 > np.exp(prior.log_fail(0.0))
    assert prior.mass_mean == suction_dataset.config_mass.mean()


def test_training_set_has_one_row_per_query_history_with_its_outcome(suction_dataset):
    frames = [config_frame(suction_dataset, c) for c in (0, 40)]
    prior = fit_physics_prior(suction_dataset, np.arange(suction_dataset.n_configs), seed=0)
    X, y = training_set(frames, prior, seed=0, per_query=2)
    assert X.shape[0] == y.shape[0] == 2 * 2 * 30
    assert y.tolist() == np.concatenate([np.repeat(f.success, 2) for f in frames]).tolist()
    X2, _ = training_set(frames, prior, seed=0, per_query=2)
    np.testing.assert_array_equal(X, X2)


def test_the_store_build_runs_the_affordance_stage():
    assert ("affordance", affordance_stage) in STAGES


def test_stage_writes_dataset_and_model_deterministically(tmp_path):
    config = BuildConfig(profile=get_profile("tiny"))
    info = affordance_stage(tmp_path / "a", config, {}, False)
    again = affordance_stage(tmp_path / "b", config, {}, False)
    assert info == again
    assert info["files"] == ["affordance/dataset.npz", "affordance/model.json",
                             "affordance/model.skops"]
    assert info["profile"] == "tiny" and info["configurations"] == 27 and info["attempts"] == 540
    for name in ("dataset.npz", "model.json"):
        assert (tmp_path / "a/affordance" / name).read_bytes() == \
            (tmp_path / "b/affordance" / name).read_bytes()
    a, b = load_affordance_model(tmp_path / "a"), load_affordance_model(tmp_path / "b")
    dataset = load_affordance_dataset(tmp_path / "a")
    attempts = dataset.attempts_of(0)
    obs = Observation(dataset.observation(attempts[0]))
    h = dataset.history(attempts[1:4], attempts[0])
    history = History(h["position"], h["force"], h["torque"], h["success"])
    np.testing.assert_array_equal(a.predict(obs, history, obs.xy), b.predict(obs, history, obs.xy))


def test_custom_profile_gets_the_small_settings(tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr("models_store.build.affordance.write_affordance_artifacts",
                        lambda root, *, profile, seed, progress: seen.update(profile=profile, seed=seed))
    custom = dataclasses.replace(get_profile("tiny"), name="mine", seed=7)
    affordance_stage(tmp_path, BuildConfig(profile=custom), {}, False)
    assert seen == {"profile": "small", "seed": 7}


def test_unknown_profile_and_missing_files_are_store_errors(tmp_path):
    with pytest.raises(StoreError, match="unknown affordance profile"):
        write_affordance_artifacts(tmp_path, profile="huge", seed=0, progress=False)
    with pytest.raises(StoreError, match="has no affordance model"):
        load_affordance_model(tmp_path)
    with pytest.raises(StoreError, match="dataset.npz is missing"):
        load_affordance_dataset(tmp_path)
