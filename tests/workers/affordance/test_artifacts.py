"""The store's affordance part: the build stage writes a deterministic dataset and a model."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models_store.build.affordance import affordance_stage, load_affordance_dataset, write_affordance_artifacts
from models_store.build.pipeline import BuildConfig
from models_store.build.profiles import get_profile
from models_store.build.stages import STAGES
from models_store.errors import StoreError
from workers.affordance.artifacts import load_affordance_model
from workers.affordance.features import Observation
from workers.affordance.history import History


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
    monkeypatch.setattr("workers.affordance.artifacts.write_affordance_artifacts",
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
