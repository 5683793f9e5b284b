"""The score model's fitting: soft outcomes, folds by object, the choice by out-of-fold log-loss."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.score import ScoreSamples, choose_score_model, fit_kind, log_loss, out_of_fold, scene_report
from workers.fusion.score import FEATURE_NAMES, ScoreModel


def samples(n_objects: int = 8, per_scene: int = 30, seed: int = 0) -> ScoreSamples:
    """Scenes whose truth is a known logistic function of one feature (classify's value); eq. 1's
    confidence (column 0) is noise, so only the models that read every feature can rank."""
    rng = np.random.default_rng(seed)
    n = n_objects * 2 * per_scene
    X = rng.uniform(0, 1, size=(n, len(FEATURE_NAMES)))
    truth = 1 / (1 + np.exp(-8 * (X[:, FEATURE_NAMES.index("classify_value")] - 0.5)))
    scene = np.repeat(np.arange(n_objects * 2), per_scene)
    return ScoreSamples({"none": X, "paper": X[:, ::-1].copy()}, truth, np.array([f"o{s // 2}" for s in scene]), scene,
                        np.array(["database", "novel"] * (n // 2)))


def test_soft_outcomes_fit_their_probability_not_a_thresholded_label():
    X = np.zeros((400, len(FEATURE_NAMES)))
    X[:, 0] = np.repeat([0.2, 0.8], 200)
    y = np.repeat([0.3, 0.7], 200)  # every grasp a robust success probability, none a 0/1 label
    for kind in ("isotonic", "logistic", "boosted"):
        p = ScoreModel(kind, fit_kind(kind, X, y, 0)).predict(X)
        np.testing.assert_allclose([p[:200].mean(), p[200:].mean()], [0.3, 0.7], atol=0.02)


def test_out_of_fold_predictions_never_see_their_own_object():
    s = samples()
    X, y = s.features["none"], s.truth.copy()
    y[s.group == "o0"] = 1.0  # an object no other object resembles: out of fold it cannot be learnt
    p = out_of_fold("boosted", X, y, s.group, 0)
    assert p[s.group == "o0"].mean() < 0.8


def test_the_choice_takes_the_least_log_loss_and_reports_ranking_per_mode_and_kind():
    s = samples()
    mode, model, comparison = choose_score_model(s, 0)
    best = min((c["log_loss"], m, k) for m, per in comparison.items() for k, c in per.items())
    assert (mode, model.kind) == best[1:] and model.kind in ("logistic", "boosted")
    assert comparison[mode][model.kind]["spearman"] > 0.8  # it ranks by the informative feature
    assert comparison["none"]["isotonic"]["spearman"] < 0.3  # eq. 1's noise alone cannot
    assert log_loss(np.full(3, 0.5), np.array([0.0, 1.0, 0.5])) == pytest.approx(np.log(2))


def test_scene_report_counts_the_first_ranked_grasp_of_each_scene():
    s = ScoreSamples({}, np.array([0.9, 0.1, 0.2, 0.8]), np.array(["a"] * 4), np.array([0, 0, 1, 1]),
                     np.array(["database"] * 4))
    assert scene_report(np.array([0.6, 0.4, 0.7, 0.3]), s)["top_success"] == 0.5
