"""Binned logistic calibration (25 bins + analytic fit) and the Brier skill confidence."""
from __future__ import annotations

import json

import numpy as np
import pytest

from workers.fusion.calibration import BinnedLogistic, brier_skill


def test_fit_recovers_a_known_logistic_and_round_trips_through_json():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 0.02, 20000)
    truth = 1 / (1 + np.exp((s - 0.008) / 0.002))  # falls with the distance, as recognition does
    y = rng.random(len(s)) < truth
    fit = BinnedLogistic.fit(s, y)
    assert len(fit.bin_count) == 25 and sum(fit.bin_count) == len(s)
    grid = np.linspace(0.0, 0.02, 9)
    np.testing.assert_allclose(fit.predict(grid), 1 / (1 + np.exp((grid - 0.008) / 0.002)), atol=0.03)
    again = BinnedLogistic.from_dict(json.loads(json.dumps(fit.to_dict())))
    np.testing.assert_allclose(again.predict(grid), fit.predict(grid))


def test_fit_refuses_a_single_score():
    from models_store.errors import StoreError

    with pytest.raises(StoreError):
        BinnedLogistic.fit([0.1, 0.1], [0, 1])


def test_brier_skill_is_one_for_a_perfect_and_zero_for_the_base_rate_predictor():
    y = np.array([0, 1, 1, 0, 1], dtype=float)
    assert brier_skill(y, y) == 1.0
    assert brier_skill(np.full(5, y.mean()), y) == pytest.approx(0.0)
    assert brier_skill(1 - y, y) == 0.0  # worse than the rate: clipped


def test_cross_fitted_skill_is_that_of_curves_fitted_on_the_other_objects():
    from workers.fusion.calibration import BinnedLogistic, brier_skill, cross_fitted_skill

    rng = np.random.default_rng(0)
    groups = np.repeat(np.arange(8), 50)
    scores = rng.uniform(size=400)
    outcomes = (rng.uniform(size=400) < scores).astype(float)  # P(success | s) = s: a curve to find
    skill = cross_fitted_skill(scores, outcomes, groups, n_folds=4, random_state=0)
    in_sample = brier_skill(BinnedLogistic.fit(scores, outcomes).predict(scores), outcomes)
    assert 0.1 < skill <= in_sample  # real skill, no more than the curve shows on its own samples
    noise = rng.uniform(size=400) < 0.3  # outcomes unrelated to the score: no skill out of fold
    assert cross_fitted_skill(scores, noise.astype(float), groups) < 0.02
