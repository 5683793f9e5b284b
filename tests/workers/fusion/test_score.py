"""The score model's input: eq. 1's terms per representation group, and history joined by eq. 1."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.isotonic import IsotonicRegression

from workers.fusion.fusion import Fused
from workers.fusion.score import FEATURE_NAMES, ScoreModel, score_features


def fused(evaluations: dict, weights: dict, proposers: list) -> Fused:
    m = len(proposers)
    speaking = sum(np.isfinite(v) * weights[k] for k, v in evaluations.items())
    shares = {k: np.where(np.isfinite(v), weights[k] / speaking, 0.0) for k, v in evaluations.items()}
    return Fused(np.zeros((m, 4, 4)), np.zeros(m), [{"representation": p} for p in proposers], np.zeros(m), {},
                 evaluations, weights, shares)


def column(X: np.ndarray, name: str) -> np.ndarray:
    return X[:, FEATURE_NAMES.index(name)]


def test_features_average_each_group_over_its_speaking_hypotheses_without_history():
    f = fused({"cluster": np.array([0.2, 0.4]), "recognition:a": np.array([0.9, np.nan]),
               "recognition:b": np.array([0.3, np.nan]), "history": np.array([1.0, 1.0])},
              {"cluster": 0.3, "recognition:a": 0.2, "recognition:b": 0.1, "history": 0.4},
              ["cluster", "recognition"])
    X = score_features(f)
    # weights without history: cluster 0.5, a 1/3, b 1/6
    np.testing.assert_allclose(column(X, "recognition_value"), [(0.2 * 0.9 + 0.1 * 0.3) / 0.3, 0.0])
    np.testing.assert_allclose(column(X, "recognition_speaks"), [1.0, 0.0])
    np.testing.assert_allclose(column(X, "recognition_weight"), [0.5, 0.5])
    np.testing.assert_allclose(column(X, "cluster_proposed"), [1.0, 0.0])
    np.testing.assert_allclose(column(X, "recognition_proposed"), [0.0, 1.0])
    # eq. 1 over those that speak: grasp 1 has the cluster alone
    np.testing.assert_allclose(column(X, "confidence"), [0.5 * 0.2 + 0.5 * (0.2 * 0.9 + 0.1 * 0.3) / 0.3, 0.4])
    np.testing.assert_allclose(column(X, "classify_speaks"), [0.0, 0.0])
    # the most probable hypothesis on its own (a, weight 0.2 against b's 0.1)
    np.testing.assert_allclose(column(X, "recognition_top_value"), [0.9, 0.0])
    np.testing.assert_allclose(column(X, "recognition_top_speaks"), [1.0, 0.0])


def test_history_joins_the_calibrated_score_by_its_eq_1_share():
    iso = IsotonicRegression(out_of_bounds="clip").fit([0.0, 1.0], [0.0, 1.0])
    f = fused({"cluster": np.array([0.2, 0.6]), "history": np.array([1.0, np.nan])},
              {"cluster": 0.75, "history": 0.25}, ["cluster", "cluster"])
    got = ScoreModel("isotonic", iso).score(f)
    assert got == pytest.approx([0.75 * 0.2 + 0.25 * 1.0, 0.6])
