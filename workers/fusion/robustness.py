"""Execution-error robustness of a grasp evaluator ([Brook11] §IV-C, eq. 4).

    C(s|g, r) = Σ_{g_p ∈ G_p(g)} C(s|g_p, r) P(g_p|g)                     (eq. 4)

with the paper's error model: the commanded grasp g itself (P = 3/9) and one perturbation of
its position along each of +x, −x, +y, −y, +z, −z by ``delta`` (P = 1/9 each). The paper notes
this is an unscented transform over (x, y, z) with centre weight W0 = 1/3 and σ = 0.47 cm; its
sigma points lie at ±√(n/(1 − W0))·σ = ±2.12σ, so the default ``delta`` is 0.01 m.
The axes are those of the frame the poses are given in (here the table frame: calibration
errors of a robot are errors of where the hand goes, not of its own axes).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

DELTA = 0.01
NOMINAL_WEIGHT = 3.0 / 9.0
PERTURBATION_WEIGHT = 1.0 / 9.0


def perturbation_set(delta: float = DELTA) -> tuple[np.ndarray, np.ndarray]:
    """The 7-point set: offsets ``(7, 3)`` metres (nominal first) and weights ``(7,)`` summing to 1."""
    offsets = np.vstack([np.zeros(3), delta * np.eye(3), -delta * np.eye(3)])
    weights = np.array([NOMINAL_WEIGHT] + [PERTURBATION_WEIGHT] * 6)
    return offsets, weights


def perturb(poses: np.ndarray, delta: float = DELTA) -> np.ndarray:
    """Every pose's 7 perturbations, ``(m, 4, 4) -> (m, 7, 4, 4)`` (translations only)."""
    offsets, _ = perturbation_set(delta)
    out = np.repeat(np.asarray(poses, dtype=np.float64)[:, None], len(offsets), axis=1)
    out[:, :, :3, 3] += offsets[None]
    return out


def robust(evaluate: Callable[[np.ndarray], np.ndarray], poses: np.ndarray, delta: float = DELTA) -> np.ndarray:
    """eq. 4 for an evaluator ``evaluate((q, 4, 4)) -> (q,)``: ``(m,)`` weighted mean over the 7-point set."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    _, weights = perturbation_set(delta)
    values = np.asarray(evaluate(perturb(poses, delta).reshape(-1, 4, 4))).reshape(len(poses), len(weights))
    return values @ weights
