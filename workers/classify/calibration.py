"""Score calibration: a forest's vote share mapped to a success probability a robot can threshold.

A forest's vote share ``p(l = 1 | g, O)`` ([Bohg16] eq. 2, 8) ranks grasps but is not a
frequency; each stand-off's forest gets a monotone (isotonic) map from vote share to the observed
success frequency, fitted on out-of-fold votes, stored as its breakpoints (plain arrays, no
pickle) and applied by linear interpolation. Why isotonic and why cross-fitted:
docs/methods/classify.md § Calibration.

:func:`reliability` and :func:`expected_calibration_error` measure it (equal-width bins, ECE =
Σ_b n_b/n · |mean score_b − success rate_b|).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Calibration:
    """A monotone map from raw score to success probability.

    Attributes
    ----------
    x : (k,) float
        Raw-score breakpoints, ascending.
    y : (k,) float
        Success probability at each breakpoint, non-decreasing, in [0, 1]; constant beyond the ends.
    """

    x: np.ndarray
    y: np.ndarray

    def __call__(self, score: np.ndarray) -> np.ndarray:
        """Calibrated probabilities ``(n,)`` of raw scores ``(n,)``."""
        return np.interp(np.asarray(score, dtype=np.float64), self.x, self.y)

    def arrays(self) -> dict[str, np.ndarray]:
        """``{"x", "y"}`` float64 arrays, to save with the store."""
        return {"x": np.asarray(self.x, dtype=np.float64), "y": np.asarray(self.y, dtype=np.float64)}




def reliability(score: np.ndarray, success: np.ndarray, n_bins: int = 10) -> dict[str, np.ndarray]:
    """Reliability diagram data over equal-width score bins of [0, 1].

    Returns
    -------
    dict
        ``edges (b+1,)``, ``count (b,)``, ``mean_score (b,)`` and ``success_rate (b,)`` (NaN in
        empty bins).
    """
    score = np.clip(np.asarray(score, dtype=np.float64).reshape(-1), 0.0, 1.0)
    success = np.asarray(success, dtype=np.float64).reshape(-1)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.clip(np.searchsorted(edges, score, side="right") - 1, 0, n_bins - 1)
    count = np.bincount(b, minlength=n_bins).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_score = np.bincount(b, weights=score, minlength=n_bins) / count
        success_rate = np.bincount(b, weights=success, minlength=n_bins) / count
    return {"edges": edges, "count": count, "mean_score": mean_score, "success_rate": success_rate}


def expected_calibration_error(score: np.ndarray, success: np.ndarray, n_bins: int = 10) -> float:
    """ECE = Σ_b (n_b / n) · |mean score_b − success rate_b| over equal-width bins (0 for no data)."""
    r = reliability(score, success, n_bins)
    n = r["count"].sum()
    if n == 0:
        return 0.0
    gap = np.abs(r["mean_score"] - r["success_rate"])
    return float(np.nansum(r["count"] * gap) / n)


def object_folds(group: np.ndarray, objects: np.ndarray, n_folds: int, random_state: int) -> np.ndarray:
    """The cross-fitting fold of every row, folds by object.

    Parameters
    ----------
    group : (e,) int — the object of each row
    objects : (k,) int — the objects to deal, in a random order from ``random_state``, into
        ``n_folds`` folds in turn
    n_folds : int
    random_state : int

    Returns
    -------
    (e,) int — each row's fold; −1 where its object was not dealt (such rows are never held out)
    """
    fold_of = np.full(int(group.max()) + 1, -1)
    fold_of[np.random.default_rng(random_state).permutation(objects)] = np.arange(len(objects)) % n_folds
    return fold_of[group]
