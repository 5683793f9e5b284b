"""Execution-error robustness of a grasp evaluator ([Brook11] §IV-C, eq. 4).

    C(s|g, r) = Σ_{g_p ∈ G_p(g)} C(s|g_p, r) P(g_p|g)                     (eq. 4)

with the paper's error model: the commanded grasp g itself (P = 3/9) and one perturbation of
its position along each of +x, −x, +y, −y, +z, −z by ``delta`` (P = 1/9 each). The paper notes
this is an unscented transform over (x, y, z) with centre weight W0 = 1/3 and σ = 0.47 cm; its
sigma points lie at ±√(n/(1 − W0))·σ = ±2.12σ, so the default ``delta`` is 0.01 m.
The axes are those of the frame the poses are given in (here the table frame: calibration
errors of a robot are errors of where the hand goes, not of its own axes). :data:`MODES` are the
error models a store's ``fusion`` stage chooses between on validation objects: none (the store's
labels already average 8 perturbations), the labeller's σ as the unscented σ, the paper's 1 cm.
An evaluator that abstains (NaN) at a perturbed pose is averaged over the points it speaks at;
where it abstains at the commanded pose it abstains. Why: docs/methods/fusion.md § Eq. 4.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

DELTA = 0.01
#: Sigma points of the 3-D unscented transform with W0 = 1/3 lie at ±√(3/(1 − W0))·σ.
UNSCENTED_SCALE = float(np.sqrt(3.0 / (1.0 - 3.0 / 9.0)))
#: Eq. 4's error models: mode -> δ in metres, or None for the labeller's σ_translation × UNSCENTED_SCALE.
MODES: dict[str, float | None] = {"none": 0.0, "labeller": None, "paper": DELTA}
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


def mode_delta(mode: str, sigma_translation: float) -> float:
    """δ (metres) of eq. 4 mode ``mode`` (:data:`MODES`) for a labeller of ``sigma_translation`` metres."""
    delta = MODES[mode]
    return UNSCENTED_SCALE * float(sigma_translation) if delta is None else float(delta)


def robust(evaluate: Callable[[np.ndarray], np.ndarray], poses: np.ndarray, delta: float = DELTA,
           nominal: np.ndarray | None = None) -> np.ndarray:
    """eq. 4 for an evaluator ``evaluate((q, 4, 4)) -> (q,)`` (NaN: abstains): ``(m,)`` weighted mean
    over the 7-point set where it speaks, NaN where it abstains at the commanded pose; ``delta`` 0:
    the commanded pose alone. ``nominal (m,)``: the values at the commanded poses when they come
    from another evaluator (explicit there, ``evaluate`` at the perturbations)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    if delta == 0:
        return np.asarray(evaluate(poses) if nominal is None else nominal, dtype=np.float64)
    _, weights = perturbation_set(delta)
    moved = perturb(poses, delta)
    if nominal is not None:
        moved = moved[:, 1:]
    values = np.asarray(evaluate(moved.reshape(-1, 4, 4)), dtype=np.float64).reshape(len(poses), -1)
    if nominal is not None:
        values = np.column_stack([np.asarray(nominal, dtype=np.float64), values])
    speaks = np.isfinite(values)
    w = np.where(speaks, weights[None], 0.0)
    out = (np.where(speaks, values, 0.0) * w).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12)
    return np.where(speaks[:, 0], out, np.nan)
