"""The leaf index holds exactly the training rows forest.apply routes to each leaf ([Bohg16] L_{m,t}, eq. 9)."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.forests import fit_forest
from workers.classify.leaf_index import build_leaf_index, load_leaf_index, save_leaf_index


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(600, 12)).astype(np.float32)
    y = (X[:, 0] + 0.5 * X[:, 1] > 0.3).astype(int)
    forest = fit_forest(X, y, random_state=1, n_estimators=7, max_features=4)
    exemplar = rng.permutation(5000)[:600]  # training rows are a subset of a larger exemplar table
    return forest, X, exemplar, build_leaf_index(forest, X, exemplar)


def test_every_node_holds_exactly_the_rows_apply_puts_there(data):
    forest, X, exemplar, index = data
    leaves = forest.apply(X)
    for t, estimator in enumerate(forest.estimators_):
        is_leaf = estimator.tree_.children_left == -1
        for node in range(estimator.tree_.node_count):
            expected = exemplar[np.flatnonzero(leaves[:, t] == node)]
            assert np.array_equal(index.members(t, node), expected)
            assert len(expected) > 0 if is_leaf[node] else len(expected) == 0  # split nodes hold no one


def test_retrieved_set_is_the_union_with_shared_tree_counts(data):
    forest, X, exemplar, index = data
    query = np.random.default_rng(9).normal(size=(1, 12)).astype(np.float32)
    reached = forest.apply(query)[0]
    retrieved, shared = index.retrieve(reached)
    leaves = forest.apply(X)
    in_leaf = leaves == reached[None, :]  # (n, T): row shares tree t's leaf with the query
    expected = np.sort(exemplar[in_leaf.any(axis=1)])
    assert np.array_equal(retrieved, expected)
    by_exemplar = dict(zip(exemplar.tolist(), in_leaf.sum(axis=1).tolist()))
    assert shared.tolist() == [by_exemplar[e] for e in retrieved.tolist()]
    assert shared.sum() == sum(len(index.members(t, m)) for t, m in enumerate(reached))  # Σ_t |L_{m*,t}|


def test_retrieve_needs_one_leaf_per_tree(data):
    *_, index = data
    with pytest.raises(ValueError):
        index.retrieve(np.zeros(index.n_trees - 1, dtype=int))


def test_save_and_load_round_trip(data, tmp_path):
    *_, index = data
    save_leaf_index(index, tmp_path / "leaves")
    loaded = load_leaf_index(tmp_path / "leaves")
    for name in ("rows", "offsets", "tree_base", "exemplar"):
        assert np.array_equal(getattr(loaded, name), getattr(index, name))
    assert np.array_equal(loaded.members(2, 1), index.members(2, 1))
