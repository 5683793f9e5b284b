"""Shape retrieval ([Bohg16] §IV-D): the eq. 9 set and its weights, placed meshes, categories, shape samples."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from models_store.store import Store
from tests.scenes import box_view
from workers.classify.retrieval import (
    category_distribution,
    exemplar_transforms,
    retrieve_cloud,
    retrieve_grasp,
    retrieved_set,
    sample_shape,
    template_frames,
)
from workers.classify.service import load_classifier, score_scene
from workers.shared.geometry import compose, invert, random_rotations_small
from workers.shared.observation import SceneObservation


@pytest.fixture(scope="module")
def model(tiny_store):
    return load_classifier(Store.open(tiny_store))


@pytest.fixture(scope="module")
def scored(model):
    points, eye = box_view()
    return score_scene(model, SceneObservation.checked(points, eye), max_candidates=20)


def random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return compose(random_rotations_small(n, 2.0, rng), rng.normal(0, 0.1, size=(n, 3)))


def test_exemplar_transform_maps_the_exemplar_grasp_onto_the_query_grasp():
    query, exemplars = random_poses(1, 0)[0], random_poses(5, 1)
    T = exemplar_transforms(query, exemplars)
    assert np.allclose(T @ exemplars, query[None], atol=1e-12)
    assert np.allclose(T[:, 3], [0, 0, 0, 1])


def test_weights_are_shared_tree_fractions_summing_to_the_mean_leaf_size(model, scored):
    best = scored.ranked()[0]
    s = scored.standoff[best]
    features = scored.features[scored.feature_row[best]]
    exemplar, weight = retrieved_set(model.forests[s], model.leaves[s], features)
    reached = model.forests[s].apply(features[None])[0]
    sizes = [len(model.leaves[s].members(t, m)) for t, m in enumerate(reached)]
    assert np.isclose(weight.sum(), np.mean(sizes))  # Σ_e |{t: e ∈ L_t}| / T = Σ_t |L_t| / T (eq. 9)
    assert weight.max() <= 1.0 and weight.min() >= 1.0 / model.leaves[s].n_trees
    assert len(np.unique(exemplar)) == len(exemplar)


def test_category_distribution_sums_weights_per_category():
    dist = category_distribution(np.array(["mug", "mug", "can", "box"]), np.array([0.5, 0.25, 0.75, 0.5]))
    assert dist == {"mug": 0.375, "can": 0.375, "box": 0.25}
    assert list(dist) == ["can", "mug", "box"]  # largest first, ties by name
    assert category_distribution(np.array([], dtype=str), np.array([])) == {}


def test_shape_samples_lie_on_the_placed_meshes_in_proportion_to_weight():
    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    T = random_poses(2, 5)
    points = sample_shape(lambda o: box, np.array([0, 0]), T, np.array([3.0, 1.0]), 4000, np.random.default_rng(0))
    assert points.shape == (4000, 3)
    local = [np.abs((invert(Ti)[:3, :3] @ points.T).T + invert(Ti)[:3, 3]) for Ti in T]
    on = [np.isclose((loc / [0.05, 0.1, 0.15]).max(axis=1), 1.0, atol=1e-9) for loc in local]
    assert (on[0] | on[1]).all()
    assert abs(on[0].sum() / 4000 - 0.75) < 0.03


def test_retrieved_exemplars_are_placed_on_the_query_template(model, scored):
    best = int(scored.ranked()[0])
    s = scored.standoff[best]
    result = retrieve_grasp(model, scored, best, max_exemplars=50)
    table = model.exemplars
    exemplar, weight = retrieved_set(model.forests[s], model.leaves[s], scored.features[scored.feature_row[best]])
    assert result["n_exemplars"] == len(exemplar)
    assert len(result["exemplars"]) == min(50, len(exemplar))
    assert [e["weight"] for e in result["exemplars"]] == np.sort(weight)[::-1][:50].tolist()
    ids = list(table.object_ids)
    # aligned at the template frames (the surface point each template saw), not at the TCPs: an
    # exemplar stopped at another depth is placed with its template origin on the query's
    query = template_frames(scored.poses[best][None], scored.depth[best:best + 1])[0]
    for e in result["exemplars"][:10]:
        rows = exemplar[np.asarray(table.object)[exemplar] == ids.index(e["object_id"])]
        depth = np.nan_to_num(np.asarray(table.depth[rows, s], dtype=np.float64), nan=float(model.standoffs[s]))
        placed = np.asarray(e["transform"]) @ template_frames(np.asarray(table.grasp_matrix[rows, s]), depth)
        assert np.isclose(placed, query, atol=1e-5).all(axis=(1, 2)).any()
    assert np.isclose(sum(result["categories"].values()), 1.0)


def test_positive_only_keeps_positive_exemplars_and_points_follow(model, scored):
    best = int(scored.ranked()[0])
    full = retrieve_grasp(model, scored, best, max_exemplars=10**6)
    positive = retrieve_grasp(model, scored, best, positive_only=True, sample_points=300, max_exemplars=10**6)
    assert positive["exemplars"] and all(e["label"] == 1 for e in positive["exemplars"])
    assert positive["n_exemplars"] == sum(e["label"] == 1 for e in full["exemplars"])
    assert len(positive["points"]) == 300


def test_retrieve_cloud_defaults_to_the_top_classified_grasp(model):
    points, eye = box_view()
    answer = retrieve_cloud(model, points, eye, max_candidates=20, max_exemplars=5)
    top = score_scene(model, SceneObservation.checked(points, eye), max_candidates=20)
    assert len(answer["results"]) == 1
    assert answer["results"][0]["grasp"]["score"] == pytest.approx(top.probability.max())
