"""plan_cloud on a real tiny-store view: ranking, contributions, naive planner, exclusions, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.errors import InputError
from models_store.store import Store
from tests.store_views import object_of, stored_view
from workers.fusion.model import load_fusion_model
from workers.fusion.names import REPRESENTATIONS
from workers.fusion.planner import NAIVE_QUALITY, plan_cloud
from workers.fusion.representations import BUILDERS, PlanInputs


@pytest.fixture(scope="module")
def model(tiny_store):
    return load_fusion_model(Store.open(tiny_store))


@pytest.fixture(scope="module")
def mug(model):
    return object_of(model.store, "mug")


@pytest.fixture(scope="module")
def view(model, mug):
    return stored_view(model.store, mug)


@pytest.fixture(scope="module")
def answer(model, view):
    return plan_cloud(model, *view, representations=["cluster", "recognition"], top_k=8, frame_id="table")


def test_grasps_are_best_first_by_score_and_their_contributions_sum_to_the_confidence(answer):
    scores = [g["score"] for g in answer["grasps"]]
    assert len(scores) == 8 and scores == sorted(scores, reverse=True) and answer["frame_id"] == "table"
    assert len({round(s, 9) for s in scores}) > 1  # the score model tells the grasps apart
    for g in answer["grasps"]:
        assert 0 <= g["score"] <= 1 and 0 <= g["confidence"] <= 1
        assert sum(g["contributions"].values()) == pytest.approx(g["confidence"])
        assert set(g["contributions"]) == {"cluster", "recognition"}
        assert g["source"]["representation"] in ("cluster", "recognition")
        assert sum(g["hypotheses"].values()) == pytest.approx(g["contributions"]["recognition"])


def test_the_true_object_is_the_top_hypothesis_and_eq_5_6_weights_sum_to_one(answer, mug):
    assert answer["hypotheses"][0]["object_id"] == mug
    p = [h["probability"] for h in answer["hypotheses"]]
    assert p == sorted(p, reverse=True)
    assert sum(answer["confidences"].values()) == pytest.approx(1.0)
    assert answer["confidences"]["cluster"] == pytest.approx(1 - max(p))


def test_naive_planner_returns_the_top_models_grasps_above_0_9(model, view):
    naive = plan_cloud(model, *view, naive=True, top_k=50)
    assert naive["grasps"] and all(g["score"] > NAIVE_QUALITY for g in naive["grasps"])
    assert {g["source"]["object_id"] for g in naive["grasps"]} == {naive["hypotheses"][0]["object_id"]}


def test_excluding_the_true_model_removes_it_from_recognition_and_regression(model, view, mug):
    novel = plan_cloud(model, *view, representations=["cluster", "recognition"], exclude_objects=[mug])
    assert mug not in [h["object_id"] for h in novel["hypotheses"]]
    assert all(mug not in g["hypotheses"] and g["source"].get("object_id") != mug for g in novel["grasps"])


def test_every_builder_is_a_representation_the_api_accepts_and_back():
    assert set(BUILDERS) == set(REPRESENTATIONS) == {"cluster", "recognition", "classify", "prototypes", "history"}


def test_a_request_naming_no_representation_leaves_out_those_of_too_little_store_skill(model):
    from workers.fusion.representations import MIN_DEFAULT_SKILL, default_names

    assert default_names({"classify": 0.4, "prototypes": 0.01, "history": {"0": 0.0}}) == [
        "cluster", "recognition", "classify", "history"]
    assert default_names({"classify": MIN_DEFAULT_SKILL, "prototypes": 0.3, "history": {}}) == [
        "cluster", "recognition", "classify", "prototypes", "history"]
    names = default_names(model.confidences)
    assert ("prototypes" in names) == (model.confidences["prototypes"] >= MIN_DEFAULT_SKILL)


def test_the_prototype_fit_joins_with_its_fits_grasps_and_their_prototype_ids(model, view):
    answer = plan_cloud(model, *view, representations=["cluster", "prototypes"], top_k=50)
    assert set(answer["confidences"]) == {"cluster", "prototypes"}
    assert sum(answer["confidences"].values()) == pytest.approx(1.0)
    ids = set(model.prototypes().dictionary.ids)
    proposed = [g for g in answer["grasps"] if g["source"]["representation"] == "prototypes"]
    assert proposed and all(g["source"]["prototype_id"] in ids for g in proposed)
    for g in answer["grasps"]:
        assert set(g["contributions"]) == {"cluster", "prototypes"}
        assert sum(g["contributions"].values()) == pytest.approx(g["confidence"])


@pytest.mark.parametrize("kwargs, field", [
    ({"representations": ["cluster", "telepathy"]}, "representations[1]"),
    ({"exclude_objects": ["no-such-object"]}, "exclude_objects[0]"),
    ({"top_k": 0}, "top_k"),
    ({"history": [{"position": [0, 0, 0], "force": [0, 0, -5000.0], "torque": [0, 0, 0], "success": True}]},
     "history[0]"),
])
def test_bad_input_names_the_field(model, view, kwargs, field):
    with pytest.raises(InputError) as err:
        plan_cloud(model, *view, **kwargs)
    assert err.value.field.startswith(field)


def test_naive_with_every_model_excluded_is_refused_naming_exclude_objects(model, view):
    with pytest.raises(InputError) as err:
        plan_cloud(model, *view, naive=True, exclude_objects=model.object_ids)
    assert err.value.field == "exclude_objects"


def test_a_cluster_of_too_few_points_is_refused(model, view):
    points, viewpoint = view
    table = points[points[:, 2] < 0.002]
    few = np.concatenate([table, points[points[:, 2] > 0.02][:40]])
    with pytest.raises(InputError) as err:
        plan_cloud(model, few, viewpoint)
    assert err.value.field == "cloud"


def test_an_impossible_force_at_a_valid_position_is_refused(model, view):
    points, _ = view
    top = points[np.argmax(points[:, 2])].tolist()
    history = [{"position": top, "force": [0, 0, -5000.0], "torque": [0, 0, 0], "success": True}]
    with pytest.raises(InputError) as err:
        plan_cloud(model, *view, history=history)
    assert err.value.field == "history[0].force"


def test_a_history_joins_as_a_representation(model, view):
    points, _ = view
    top = points[np.argmax(points[:, 2])].tolist()
    history = [{"position": top, "force": [0, 0, -2.0], "torque": [0, 0, 0], "success": True}]
    answer = plan_cloud(model, *view, representations=["cluster", "history"], history=history, top_k=3)
    assert "history" in answer["confidences"] and all("history" in g["contributions"] for g in answer["grasps"])


def test_the_classifier_scores_a_pool_explicitly_once_however_often_it_is_fused(model, view, monkeypatch):
    import workers.fusion.representations as representations
    from workers.fusion.fusion import pool
    from workers.fusion.observation import observe

    inputs = PlanInputs(obs=observe(*view), names=["cluster", "classify"], exclude=set(), seed=0)
    reps = [r for n in inputs.names for r in BUILDERS[n](model, inputs)]
    classify = reps[-1]
    poses = pool(reps)[0].poses
    calls = []
    real = representations.score_poses
    monkeypatch.setattr(representations, "score_poses", lambda *a: calls.append(1) or real(*a))
    first = classify.explicit(poses)
    np.testing.assert_array_equal(classify.explicit(poses), first)
    assert len(calls) == 1 and np.isfinite(first).any()
    classify.explicit(poses[1:])  # another pool is scored again
    assert len(calls) == 2
