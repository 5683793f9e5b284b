"""workers.classify.forest: exemplar table and features from a real store, forest fit, skops round trip."""
from __future__ import annotations

import numpy as np
import pytest
import skops.io as sio
from sklearn.metrics import matthews_corrcoef
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from models_store.build.forests import (
    CALIBRATION_TREES,
    FEATURE_GRID,
    FOREST_PARAMS,
    binned,
    fit_forest,
    forest_scorer,
    save_forest,
)
from models_store.errors import InputError, StoreError
from models_store.exemplars import exemplar_table
from models_store.store import Store
from workers.classify.forest import exemplar_features, load_forest, positive_probability
from workers.classify.probes import probe_features


@pytest.fixture(scope="module")
def store(tiny_store) -> Store:
    return Store.open(tiny_store)


def separable(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Labels decided by feature 3's sign; 9 noise features."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 10))
    return X, (X[:, 3] > 0).astype(np.uint8)


def test_forest_separates_a_threshold_concept_with_mcc_one():
    X, y = separable(600, 0)
    Xt, yt = separable(400, 1)
    yt = yt[np.abs(Xt[:, 3]) > 0.1]  # leave a margin: the learnt threshold is within the gap
    Xt = Xt[np.abs(Xt[:, 3]) > 0.1]
    forest = fit_forest(X, y, random_state=0)
    assert matthews_corrcoef(yt, positive_probability(forest, Xt) > 0.5) == 1.0


def test_forest_uses_the_paper_parameters_and_clips_max_features():
    X, y = separable(200, 0)
    forest = fit_forest(X, y, random_state=0)
    assert (forest.n_estimators, forest.criterion, forest.min_samples_leaf) == (15, "gini", 5)
    assert forest.max_features == 10  # 60 candidates asked, only 10 features exist
    assert forest.n_jobs == 1
    assert FOREST_PARAMS["max_features"] == 60
    for tree in forest.estimators_:
        assert tree.tree_.n_node_samples[tree.tree_.children_left == -1].min() >= 5


def test_forest_is_fitted_on_binned_features_and_splits_between_grid_values():
    rng = np.random.default_rng(5)
    X = rng.uniform(-0.05, 0.05, size=(400, 6)).astype(np.float32)  # metres, like probe features
    y = (X[:, 0] + 0.5 * X[:, 2] > 0.004).astype(np.uint8)
    forest = fit_forest(X, y, random_state=3)
    assert FEATURE_GRID == 0.0005
    same = fit_forest(binned(X, FEATURE_GRID), y, random_state=3, grid=0)
    np.testing.assert_array_equal(positive_probability(forest, X), positive_probability(same, X))
    # every split falls midway between two grid values the node holds: a multiple of half a step
    def halves(f):
        return np.concatenate([t.tree_.threshold[t.tree_.children_left != -1] for t in f.estimators_]) / (FEATURE_GRID / 2)

    on_edges = halves(forest)
    np.testing.assert_allclose(on_edges, np.round(on_edges), atol=1e-3)
    assert np.mean(np.round(on_edges).astype(int) % 2 == 1) > 0.5  # mostly on bin edges
    raw = halves(fit_forest(X, y, random_state=3, grid=0))
    assert np.mean(np.abs(raw - np.round(raw)) > 1e-3) > 0.5  # raw features split anywhere


def test_calibration_fold_forests_have_fewer_trees_than_the_served_one():
    X, y = separable(200, 0)
    assert CALIBRATION_TREES == 4 < FOREST_PARAMS["n_estimators"]
    assert forest_scorer(0)(X, y).args[0].n_estimators == CALIBRATION_TREES
    assert forest_scorer(0, n_estimators=15)(X, y).args[0].n_estimators == 15


def test_forest_overrides_apply_and_the_seed_makes_it_reproducible():
    X, y = separable(300, 2)
    a = fit_forest(X, y, random_state=7, n_estimators=4, min_samples_leaf=2)
    b = fit_forest(X, y, random_state=7, n_estimators=4, min_samples_leaf=2)
    assert len(a.estimators_) == 4
    np.testing.assert_array_equal(positive_probability(a, X), positive_probability(b, X))


def test_one_class_forest_gives_probability_zero():
    X, _ = separable(50, 0)
    forest = fit_forest(X, np.zeros(50, dtype=np.uint8), random_state=0)
    np.testing.assert_array_equal(positive_probability(forest, X), np.zeros(50))


def test_fit_rejects_mismatched_labels():
    with pytest.raises(InputError):
        fit_forest(np.zeros((5, 3)), np.zeros(4), random_state=0)


def test_saved_forest_loads_and_predicts_identically(tmp_path):
    X, y = separable(300, 3)
    forest = fit_forest(X, y, random_state=0)
    save_forest(forest, tmp_path / "f" / "forest.skops")
    loaded = load_forest(tmp_path / "f" / "forest.skops")
    np.testing.assert_array_equal(positive_probability(loaded, X), positive_probability(forest, X))


def test_load_refuses_untrusted_types_and_non_forests(tmp_path):
    sio.dump(make_pipeline(FunctionTransformer(np.exp)), tmp_path / "exp.skops")
    with pytest.raises(StoreError, match="refuses"):
        load_forest(tmp_path / "exp.skops")
    sio.dump({"a": 1}, tmp_path / "dict.skops")
    with pytest.raises(StoreError, match="not a RandomForestClassifier"):
        load_forest(tmp_path / "dict.skops")
    (tmp_path / "junk.skops").write_bytes(b"not a zip")
    with pytest.raises(StoreError):
        load_forest(tmp_path / "junk.skops")


def test_exemplar_table_partitions_objects_by_set_and_split(store):
    table = exemplar_table(store)
    n_rolls, s = store.manifest["n_rolls"], len(store.manifest["standoffs"])
    assert len(table) == store.manifest["counts"]["templates"]
    assert table.label.shape == (len(table), s) and table.grasp_matrix.shape == (len(table), s, 4, 4)
    assert set(np.unique(table.roll)) == set(range(n_rolls))
    by_split = [table.rows("all", sp) for sp in ("train", "validation", "test")]
    assert sum(map(len, by_split)) == len(table.rows("all"))
    assert not set(by_split[0]) & set(by_split[2])
    assert "bottles" not in set(table.set[table.rows("all")])
    assert len(table.rows("bottles")) + len(table.rows("all")) == len(table)
    with pytest.raises(InputError):
        table.rows("huge")


def test_exemplar_features_are_the_rolled_probe_features_of_the_stored_templates(store):
    table = exemplar_table(store)
    rows = np.array([len(table) - 1, 5, 5, 0, 1234])
    X = exemplar_features(store, rows)
    pairs = np.asarray(store.manifest["probe_pairs"])
    offsets = store.array("exemplars/template_offsets")
    assert X.shape == (5, 900) and X.dtype == np.float32
    for k, row in enumerate(rows):
        i = table.object[row]
        templates = np.asarray(store.object_array(table.object_ids[i], "templates"), dtype=np.float32)
        expected = probe_features(templates, pairs, store.manifest["n_rolls"])
        np.testing.assert_array_equal(X[k], expected[table.template[row] - offsets[i], table.roll[row]])
    np.testing.assert_array_equal(exemplar_features(store)[rows], X)
    with pytest.raises(InputError):
        exemplar_features(store, np.array([len(table)]))
