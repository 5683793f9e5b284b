"""Score calibration: isotonic maps fitted on data, and the reliability measures."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.forests import fit_calibration
from workers.classify.calibration import Calibration, expected_calibration_error, object_folds, reliability


def test_an_overconfident_score_is_mapped_to_the_observed_success_rate():
    # scores of 0.9 succeed 30 % of the time and scores of 0.1 never: the map learns exactly that
    rng = np.random.default_rng(0)
    score = np.repeat([0.1, 0.9], 5000)
    success = np.concatenate([np.zeros(5000), rng.random(5000) < 0.3]).astype(float)
    calibration = fit_calibration(score, success)
    assert calibration(np.array([0.9]))[0] == pytest.approx(success[5000:].mean())
    assert calibration(np.array([0.1]))[0] == 0.0
    assert expected_calibration_error(score, success) == pytest.approx(0.5 * (0.9 - success[5000:].mean()) + 0.05)
    assert expected_calibration_error(calibration(score), success) == pytest.approx(0.0, abs=1e-12)


def test_the_map_is_monotone_and_clipped_to_its_ends():
    rng = np.random.default_rng(1)
    score = rng.random(2000)
    success = (rng.random(2000) < score**2).astype(float)
    calibration = fit_calibration(score, success)
    grid = np.linspace(-0.5, 1.5, 101)
    mapped = calibration(grid)
    assert np.all(np.diff(mapped) >= 0) and mapped.min() >= 0 and mapped.max() <= 1
    assert mapped[0] == calibration(np.array([score.min()]))[0]


def test_no_data_gives_the_identity():
    calibration = fit_calibration(np.array([]), np.array([]))
    np.testing.assert_allclose(calibration(np.array([0.0, 0.25, 1.0])), [0.0, 0.25, 1.0])


def test_reliability_bins_count_every_score_once():
    r = reliability(np.array([0.0, 0.05, 0.55, 1.0]), np.array([0, 1, 1, 1]), n_bins=10)
    assert r["count"].sum() == 4 and r["count"][0] == 2 and r["count"][9] == 1
    assert r["success_rate"][0] == 0.5 and np.isnan(r["success_rate"][3])


def test_arrays_round_trip():
    c = Calibration(np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.2, 0.9]))
    again = Calibration(**c.arrays())
    np.testing.assert_allclose(again(np.array([0.25, 0.75])), [0.1, 0.55])


def test_cross_fitted_calibration_learns_from_out_of_fold_votes_only():
    # two kinds of templates by object: feature 1 -> always succeeds, feature 0 -> never.
    # Out of fold, each object's votes come from forests that never saw it, so the map is learnt
    # from honest votes: a vote of 1 maps to 1 and a vote of 0 to 0.
    from models_store.build.forests import cross_fitted_calibration

    rng = np.random.default_rng(0)
    group = np.repeat(np.arange(8), 50)
    kind = np.repeat(np.arange(8) % 2, 50)
    X = np.column_stack([kind + rng.normal(0, 0.01, len(kind)), rng.random((len(kind), 3))]).astype(np.float32)
    y = kind.astype(np.uint8)
    rows = np.arange(len(y))
    calibration = cross_fitted_calibration(X, y, group, rows, rows, random_state=0, n_folds=4)
    np.testing.assert_allclose(calibration(np.array([0.0, 1.0])), [0.0, 1.0])


def test_cross_fitting_fits_the_given_scorer_on_every_fold_but_the_one_it_scores():
    from models_store.build.forests import cross_fitted_calibration

    group = np.repeat(np.arange(8), 5)
    X = group[:, None].astype(np.float32)  # a row's feature is its object
    y = (group % 2).astype(np.uint8)
    rows, seen = np.arange(len(y)), []

    def scorer(X_fit, y_fit):
        fitted = set(X_fit[:, 0].astype(int).tolist())

        def probability(X_held):
            seen.append((fitted, set(X_held[:, 0].astype(int).tolist())))
            return (X_held[:, 0] % 2).astype(np.float64)
        return probability

    calibration = cross_fitted_calibration(X, y, group, rows, rows, random_state=0, n_folds=4, scorer=scorer)
    assert len(seen) == 4
    assert all(not fitted & held and fitted | held == set(range(8)) for fitted, held in seen)
    assert set().union(*(held for _, held in seen)) == set(range(8))  # every object scored once, out of fold
    np.testing.assert_allclose(calibration(np.array([0.0, 1.0])), [0.0, 1.0])


def test_object_folds_keep_an_objects_rows_together_and_leave_undealt_objects_out():
    group = np.repeat(np.arange(10), 3)
    fold = object_folds(group, np.arange(8), n_folds=4, random_state=0)
    assert all(len(set(fold[group == o])) == 1 for o in range(10))  # an object's rows share a fold
    assert (fold[group >= 8] == -1).all()  # objects 8 and 9 were not dealt
    assert sorted(np.bincount(fold[group < 8]) // 3) == [2, 2, 2, 2]  # eight objects, two a fold


def test_cross_fitting_fits_on_fit_x_and_scores_the_raw_features():
    from models_store.build.forests import cross_fitted_calibration

    group = np.repeat(np.arange(8), 5)
    X = group[:, None].astype(np.float32)
    y = (group % 2).astype(np.uint8)
    rows, seen = np.arange(len(y)), []

    def scorer(X_fit, y_fit):
        seen.append(("fit", float(X_fit.min())))

        def probability(X_held):
            seen.append(("score", float(X_held.max())))
            return (X_held[:, 0] % 2).astype(np.float64)
        return probability

    cross_fitted_calibration(X, y, group, rows, rows, random_state=0, n_folds=4, scorer=scorer, fit_X=X + 100)
    assert all(v >= 100 for kind, v in seen if kind == "fit") and all(v < 100 for kind, v in seen if kind == "score")
    assert [kind for kind, _ in seen].count("fit") == 4
