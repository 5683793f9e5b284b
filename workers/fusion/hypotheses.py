"""Confidences of the cluster and of the n recognition hypotheses ([Brook11] §IV-E, eq. 5–6).

With P(r_d^i|o) the calibrated probability that recognition result i is correct:

    C(r_c|o)   = 1 − max_k P(r_d^k|o)                                   (eq. 5)
    C(r_d^i|o) = P(r_d^i|o) / Σ_j P(r_d^j|o) · max_k P(r_d^k|o)          (eq. 6)

so the best recognition result sets the split between the cluster and the recognition
representations, and within recognition only the relative probabilities count (the number of
results kept does not change the total). The confidences sum to 1.
"""
from __future__ import annotations

import numpy as np


def confidences(probability: np.ndarray) -> tuple[float, np.ndarray]:
    """``(C(r_c|o), C(r_d^i|o) (n,))`` from the hypotheses' ``probability (n,)`` (eq. 5–6).

    With no hypotheses (``n = 0``) the cluster holds all the confidence.
    """
    p = np.asarray(probability, dtype=np.float64).reshape(-1)
    if not len(p) or not p.max() > 0:
        return 1.0, np.zeros(len(p))
    best = float(p.max())
    return 1.0 - best, p / p.sum() * best
