"""Raw score → probability maps fitted on store data ([Brook11] §IV-A Fig. 3, §IV-B Fig. 5).

[Brook11] turns each planner's internal quality metric into a comparable probability the same
way twice: collect raw scores with known outcomes, bin them ("for a raw score falling in each
of 25 discrete intervals, we computed the ratio of correct results … vs. total"), and fit an
"analytical model" to the binned ratios. :class:`BinnedLogistic` is that procedure: 25
equal-width bins over the observed score range, then a logistic curve
p(s) = 1 / (1 + exp(−(a + b·z))), z = (s − mean)/std, fitted to the bins' ratios by least
squares weighted by each bin's count (scipy ``least_squares``). The logistic is the analytic
form chosen here (the paper does not name its curve; its Fig. 3 and 5 are sigmoid-like).

Stored without pickle: :meth:`to_dict` / :meth:`from_dict` are plain JSON (the fit's
parameters and the bins it was fitted on, for the report).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from models_store.errors import StoreError
from workers.classify.calibration import object_folds

N_BINS = 25
#: Bound on the logistic's coefficients (in standardised score units): keeps a fit on
#: separable or one-class data finite instead of a step at ±∞.
MAX_COEFFICIENT = 30.0


@dataclass(frozen=True)
class BinnedLogistic:
    """A fitted raw-score → probability curve.

    Attributes
    ----------
    a, b : float — logistic intercept and slope on the standardised score
    mean, std : float — standardisation of the raw score
    bin_edges : list of float, (n_bins + 1,)
    bin_ratio : list of float or None, (n_bins,) — mean outcome per bin (None: empty bin)
    bin_count : list of int, (n_bins,)
    """

    a: float
    b: float
    mean: float
    std: float
    bin_edges: list
    bin_ratio: list
    bin_count: list

    @classmethod
    def fit(cls, scores: np.ndarray, outcomes: np.ndarray, n_bins: int = N_BINS) -> "BinnedLogistic":
        """Fit on raw ``scores (n,)`` and ``outcomes (n,)`` in [0, 1] (labels or success probabilities).

        Raises
        ------
        StoreError
            Fewer than two scores, or all scores equal (nothing to fit a curve to).
        """
        s = np.asarray(scores, dtype=np.float64).reshape(-1)
        y = np.asarray(outcomes, dtype=np.float64).reshape(-1)
        if len(s) < 2 or not np.ptp(s) > 0:
            raise StoreError(f"calibration needs at least two distinct scores, got {len(s)}")
        edges = np.linspace(s.min(), s.max(), n_bins + 1)
        which = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, n_bins - 1)
        count = np.bincount(which, minlength=n_bins)
        ratio = np.bincount(which, weights=y, minlength=n_bins) / np.maximum(count, 1)
        centre = (edges[:-1] + edges[1:]) / 2
        mean, std = float(s.mean()), float(s.std())
        z, used = (centre - mean) / std, count > 0
        sqrt_w = np.sqrt(count[used])

        def residual(p: np.ndarray) -> np.ndarray:
            return sqrt_w * (_sigmoid(p[0] + p[1] * z[used]) - ratio[used])

        fit = least_squares(residual, x0=np.zeros(2), bounds=(-MAX_COEFFICIENT, MAX_COEFFICIENT))
        return cls(a=float(fit.x[0]), b=float(fit.x[1]), mean=mean, std=std, bin_edges=edges.tolist(),
                   bin_ratio=[float(r) if c else None for r, c in zip(ratio, count)],
                   bin_count=count.tolist())

    def predict(self, scores: np.ndarray) -> np.ndarray:
        """p(s) for raw ``scores`` (any shape)."""
        z = (np.asarray(scores, dtype=np.float64) - self.mean) / self.std
        return _sigmoid(self.a + self.b * z)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "BinnedLogistic":
        return cls(**d)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x)))


def brier_skill(probability: np.ndarray, outcome: np.ndarray) -> float:
    """1 − Brier(p)/Brier(base rate), clipped to [0, 1]: how much a predictor beats knowing the rate.

    Used as the confidence C(r|o) of the representations [Brook11] has no formula for (the
    template classifier, the exploration history): 0 when its probabilities are no better than
    the training base rate, 1 for a perfect predictor.
    """
    p = np.asarray(probability, dtype=np.float64)
    y = np.asarray(outcome, dtype=np.float64)
    reference = np.mean((y.mean() - y) ** 2)
    if not reference > 0:
        return 0.0
    return float(np.clip(1.0 - np.mean((p - y) ** 2) / reference, 0.0, 1.0))


def cross_fitted_skill(scores: np.ndarray, outcomes: np.ndarray, groups: np.ndarray, n_folds: int = 4,
                       random_state: int = 0) -> float:
    """Out-of-fold :func:`brier_skill` of a :class:`BinnedLogistic` curve, folds by group.

    The groups (objects) are dealt into ``n_folds`` folds in a random order; each fold's samples
    are predicted by the curve fitted on the other folds. The skill of a curve scored on the
    samples it was fitted to flatters it (more so the fewer the samples); this is what the curve
    fitted on all of them can be expected to do on objects it has not seen. A fold whose
    training samples cannot be fitted (fewer than two distinct scores) predicts their mean.

    Parameters
    ----------
    scores, outcomes : (n,) float — raw scores and outcomes in [0, 1]
    groups : (n,) hashable — the object each sample is of
    n_folds : int
    random_state : int — the order the groups are dealt in
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    y = np.asarray(outcomes, dtype=np.float64).reshape(-1)
    names, group = np.unique(np.asarray(groups), return_inverse=True)
    fold = object_folds(group.reshape(-1), np.arange(len(names)), n_folds, random_state)
    predicted = np.empty_like(y)
    for f in range(min(n_folds, len(names))):
        held, train = fold == f, fold != f
        if len(np.unique(s[train])) >= 2:
            predicted[held] = BinnedLogistic.fit(s[train], y[train]).predict(s[held])
        else:
            predicted[held] = y[train].mean() if train.any() else y.mean()
    return brier_skill(predicted, y)
