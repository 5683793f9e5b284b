"""The served ``score``: a success probability fitted on validation objects over eq. 1's terms.

Eq. 1's C(s|g, o) ranks and reports what the representations say; [Brook11] calls it "at best a
conservative estimate". ``score`` maps each pooled grasp's :func:`score_features` (per
representation group: its C(s|g, r) over the hypotheses that speak, whether any speaks, its eq.
5–6 weight, whether it proposed the grasp; and eq. 1 itself) to P(success) with the model the
store's ``fusion`` stage chose by cross-fitted log-loss (:mod:`models_store.build.fusion`). The
exploration history never occurs in that stage's scenes: its calibrated affordance joins by eq. 1,
``(1 − v_h)·score + v_h·C(s|g, history)``. Why each: docs/methods/fusion.md § The score.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.isotonic import IsotonicRegression
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline

from models_store.skops_file import load_trusted
from workers.fusion.fusion import Fused

#: The representation groups the score model reads (``history`` joins afterwards, module text).
GROUPS = ("cluster", "recognition", "classify", "prototypes")
HISTORY = "history"
FEATURE_NAMES = (("confidence", "recognition_top_value", "recognition_top_speaks")
                 + tuple(f"{g}_{f}" for g in GROUPS for f in ("value", "speaks", "weight", "proposed")))
#: Non-default types a skops file of one of the candidate models holds.
TRUSTED_TYPES = ("sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
                 "sklearn.ensemble._hist_gradient_boosting.binning._BinMapper")
ESTIMATORS = (IsotonicRegression, Pipeline, LogisticRegression, HistGradientBoostingClassifier)


def group_of(key: str) -> str:
    """The representation group of a representation key (``"recognition:mug-0007"`` → ``"recognition"``)."""
    return key.split(":", 1)[0]


def score_features(fused: Fused) -> np.ndarray:
    """The score model's input of every pooled grasp, ``(m, len(FEATURE_NAMES))`` float.

    Over the representations outside ``history`` only (module text): eq. 1 renormalised over
    those that speak, and per group of :data:`GROUPS` its weight-averaged C(s|g, r) over its
    speaking members (0 where none speaks), whether any speaks, its share of the weights
    (renormalised without ``history``) and whether it proposed the grasp; and the most probable
    recognition hypothesis's own C(s|g, r) and whether it speaks.
    """
    m = len(fused.confidence)
    keys = [k for k in fused.evaluations if group_of(k) in GROUPS]
    total = sum(fused.weights[k] for k in keys)
    weight = {k: (fused.weights[k] / total if total > 0 else 0.0) for k in keys}
    columns, num, den = {}, np.zeros(m), np.zeros(m)
    for g in GROUPS:
        mine = [k for k in keys if group_of(k) == g]
        g_num, g_den = np.zeros(m), np.zeros(m)
        for k in mine:
            speaks = np.isfinite(fused.evaluations[k])
            g_num += np.where(speaks, weight[k] * np.nan_to_num(fused.evaluations[k]), 0.0)
            g_den += np.where(speaks, weight[k], 0.0)
        num, den = num + g_num, den + g_den
        columns[f"{g}_value"] = np.where(g_den > 0, g_num / np.where(g_den > 0, g_den, 1.0), 0.0)
        columns[f"{g}_speaks"] = (g_den > 0).astype(np.float64)
        columns[f"{g}_weight"] = np.full(m, sum(weight[k] for k in mine))
        columns[f"{g}_proposed"] = np.array([s.get("representation") == g for s in fused.sources], dtype=np.float64)
    columns["confidence"] = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    hypotheses = [k for k in keys if group_of(k) == "recognition"]
    top = fused.evaluations[max(hypotheses, key=lambda k: fused.weights[k])] if hypotheses else np.full(m, np.nan)
    columns["recognition_top_value"] = np.nan_to_num(top)
    columns["recognition_top_speaks"] = np.isfinite(top).astype(np.float64)
    return np.column_stack([columns[n] for n in FEATURE_NAMES]) if m else np.zeros((0, len(FEATURE_NAMES)))


@dataclass(frozen=True)
class ScoreModel:
    """A fitted map of :func:`score_features` to P(success).

    Attributes
    ----------
    kind : str — ``"isotonic"`` (of eq. 1's confidence), ``"logistic"`` or ``"boosted"`` (of every feature)
    estimator : the fitted scikit-learn model
    """

    kind: str
    estimator: object

    def predict(self, features: np.ndarray) -> np.ndarray:
        """P(success) ``(m,)`` in [0, 1] of ``features (m, len(FEATURE_NAMES))``."""
        X = np.asarray(features, dtype=np.float64).reshape(-1, len(FEATURE_NAMES))
        if not len(X):
            return np.zeros(0)
        if self.kind == "isotonic":
            return np.clip(self.estimator.predict(X[:, 0]), 0.0, 1.0)
        return self.estimator.predict_proba(X)[:, 1]

    def score(self, fused: Fused) -> np.ndarray:
        """``score`` of every pooled grasp of ``fused`` (history mixed in by eq. 1, module text)."""
        score = self.predict(score_features(fused))
        for key, value in fused.evaluations.items():
            if group_of(key) == HISTORY:
                share = fused.shares[key]
                score = (1.0 - share) * score + share * np.nan_to_num(value)
        return score


def load_score_model(path: Path, kind: str) -> ScoreModel:
    """The score model of kind ``kind`` in skops file ``path`` (StoreError if unreadable or untrusted)."""
    return ScoreModel(kind, load_trusted(path, TRUSTED_TYPES, ESTIMATORS))
