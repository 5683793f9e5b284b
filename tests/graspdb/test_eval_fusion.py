"""``graspdb eval fusion``: its metrics on known numbers, and the planner variants on a real view."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.evals import fusion
from models_store.store import Store
from workers.fusion.model import load_fusion_model
from workers.fusion.observation import observe
from tests.store_views import object_of, stored_view


def test_ece_is_zero_when_confidence_matches_truth_and_the_offset_otherwise():
    c = np.array([0.15, 0.15, 0.55, 0.85])
    assert fusion.reliability(c, c)["ece"] == pytest.approx(0.0)
    assert fusion.reliability(c, c - 0.1)["ece"] == pytest.approx(0.1)


def test_precision_at_the_cutoff_counts_only_confident_grasps():
    c = np.array([0.9, 0.7, 0.61, 0.2])
    t = np.array([0.95, 0.5, 0.85, 1.0])
    assert fusion.precision_above(c, t, 0.6, 0.8) == pytest.approx(2 / 3)
    assert np.isnan(fusion.precision_above(c, t, 0.95, 0.8))


def test_variants_are_the_full_planner_leave_one_out_and_singles():
    v = fusion.variants()
    assert v["collaborative"] == fusion.FULL and len(v) == 1 + len(fusion.FULL) + 2
    assert all(name not in v[f"without {name}"] for name in fusion.FULL)


def test_every_variant_ranks_its_grasps_and_naive_uses_the_top_models_grasps(tiny_store):
    model = load_fusion_model(Store.open(tiny_store))
    obs = observe(*stored_view(model.store, object_of(model.store, "mug")))
    plans = fusion.plan_variants(model, obs, set(), seed=0)
    assert set(plans) == {"naive", *fusion.variants()}
    for name, (poses, confidence) in plans.items():
        assert len(poses) == len(confidence) <= fusion.TOP_K
        assert list(confidence) == sorted(confidence, reverse=True)
    assert (plans["naive"][1] > 0.9).all()
