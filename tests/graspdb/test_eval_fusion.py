"""``graspdb eval fusion``: its metrics on known numbers, and the planner variants on a real view."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.evals import fusion
from models_store.store import Store
from tests.store_views import object_of, stored_view
from workers.fusion.model import load_fusion_model
from workers.fusion.observation import observe


def test_precision_at_the_cutoff_counts_only_confident_grasps():
    c = np.array([0.9, 0.7, 0.61, 0.2])
    t = np.array([0.95, 0.5, 0.85, 1.0])
    assert fusion.precision_above(c, t, 0.6, 0.8) == pytest.approx(2 / 3)
    assert np.isnan(fusion.precision_above(c, t, 0.95, 0.8))


def test_variants_are_the_full_planner_leave_one_out_and_singles():
    v = fusion.variants()
    assert v["collaborative"] == fusion.FULL and len(v) == 1 + 2 * len(fusion.FULL)
    assert all(name not in v[f"without {name}"] for name in fusion.FULL)
    assert all(v[f"{name} only"] == (name,) for name in fusion.FULL)
    assert "prototypes" in fusion.FULL


def test_summary_counts_top_grasp_successes_and_the_ece_of_returned_grasps():
    returned = [fusion.Returned("a", "database", "collaborative", np.array([0.69, 0.2]), np.array([0.5, 0.4]),
                                np.array([0.9, 0.0])),
                fusion.Returned("b", "database", "collaborative", np.array([0.65]), np.array([0.1]), np.array([0.3]))]
    s = fusion.summarise({"returned": returned})["database/collaborative"]
    assert s["top_success"] == 1 and s["any_success"] == 1 and s["grasps"] == 3 and s["above_cutoff"] == 2
    assert s["precision_at_cutoff"] == pytest.approx(0.5)
    # bins: 0.2 -> truth 0.0 (|0.2|); [0.6, 0.7) -> mean score 0.67 vs truth 0.6 (|0.07| twice)
    assert s["ece"] == pytest.approx((0.2 + 2 * 0.07) / 3)
    # the confidence: 0.5 -> 0.9, 0.4 -> 0.0, 0.1 -> 0.3, each its own bin
    assert s["ece_confidence"] == pytest.approx((0.4 + 0.4 + 0.2) / 3)
    assert np.isnan(s["spearman_score"])  # fewer than three grasps a scene: no rank correlation


def test_within_scene_spearman_of_score_and_of_confidence():
    r = fusion.Returned("a", "novel", "collaborative", np.array([0.9, 0.5, 0.4, 0.1]), np.array([0.1, 0.2, 0.3, 0.4]),
                        np.array([1.0, 0.6, 0.7, 0.0]))
    assert r.spearman("score") == pytest.approx(0.8) and r.spearman("confidence") == pytest.approx(-0.8)


def test_every_variant_ranks_its_grasps_and_naive_uses_the_top_models_grasps(tiny_store):
    model = load_fusion_model(Store.open(tiny_store))
    obs = observe(*stored_view(model.store, object_of(model.store, "mug")))
    plans = fusion.plan_variants(model, obs, set(), seed=0)
    assert set(plans) == {"naive", *fusion.variants()}
    for name, plan in plans.items():
        assert len(plan.poses) == len(plan.score) == len(plan.confidence) <= fusion.TOP_K
        assert list(plan.score) == sorted(plan.score, reverse=True)
    assert (plans["naive"].score > 0.9).all()


def test_the_novel_condition_s_classifier_never_saw_a_test_object(tiny_store):
    model = load_fusion_model(Store.open(tiny_store))
    novel = fusion.novel_model(model, seed=0)
    table = novel.classifier().exemplars
    split = table.object_split[table.object]
    for leaves in novel.classifier().leaves:
        assert set(split[leaves.exemplar]) == {"train"}  # its leaves hold train exemplars only
    assert "test" in set(split[model.classifier().leaves[0].exemplar])  # the served forests' do not
    assert novel.store is model.store and novel.models is model.models  # everything else is shared



def test_the_report_marks_the_error_model_and_score_model_the_store_chose():
    doc = {"robustness": "none", "score": {"kind": "boosted", "scenes": 4, "samples": 40, "mean_truth": 0.3,
                                           "comparison": {"none": {"boosted": {"log_loss": 0.3, "top_success": 0.5,
                                                                               "spearman": 0.6},
                                                                   "isotonic": {"log_loss": 0.4, "top_success": 0.25,
                                                                                "spearman": 0.5}}}}}
    table = [line for block in fusion.choice_lines(doc) for line in block.splitlines() if line.startswith("| none")]
    assert table == ["| none | boosted | 0.3 | 0.500 | 0.600 | **chosen** |", "| none | isotonic | 0.4 | 0.250 | 0.500 |  |"]
