"""The next most informative grasp to try (beyond [Veres20], which samples attempts at random).

With E up to 160 graspable object points (table frame, metres), p_j the model's success
probability at e_j and h the binary entropy, U = Σ_j h(p_j) (nats). A candidate x ∈ C ⊂ E (48
points) succeeds with probability p_x, adding the reading F = (0, 0, −m̂ g), τ = (ĉ − x) × F, or
fails, adding F = τ = 0; ``next_best`` maximises the one-step expected information gain

    G(x) = U − [p_x U(history + success at x) + (1 − p_x) U(history + failure at x)]

(the first on ties). Why not the centre-of-mass covariance: docs/methods/affordance.md § The
next best grasp.
"""
from __future__ import annotations

import numpy as np

from workers.affordance.com import GRAVITY, estimate_com
from workers.affordance.features import Observation
from workers.affordance.history import History, HistoryBatch
from workers.affordance.model import AffordanceModel

N_CANDIDATES = 48
N_EVALUATION = 160


def farthest_point_order(xy: np.ndarray, m: int) -> np.ndarray:
    """Indices of up to ``m`` points of ``xy (n, 2)`` by farthest-point sampling.

    Starts at the point nearest the centroid; deterministic. Returns ``(min(m, n),)`` int.
    """
    m = min(m, len(xy))
    chosen = [int(np.argmin(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))]
    dist = np.linalg.norm(xy - xy[chosen[0]], axis=1)
    for _ in range(m - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(xy - xy[nxt], axis=1))
    return np.asarray(chosen)


def binary_entropy(p: np.ndarray) -> np.ndarray:
    """h(p) in nats, elementwise (0 at p ∈ {0, 1})."""
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return -(p * np.log(p) + (1 - p) * np.log1p(-p))


def expected_entropy_reduction(model: AffordanceModel, obs: Observation, history: History,
                               candidates: np.ndarray, evaluation: np.ndarray) -> np.ndarray:
    """G(x) of the module docstring for each candidate.

    Parameters
    ----------
    model : AffordanceModel
    obs : Observation
    history : History, table frame of ``obs``
    candidates : (C, 3) float, metres — points that could be tried next
    evaluation : (E, 3) float, metres — points whose success uncertainty is summed

    Returns
    -------
    (C,) float, nats
    """
    est = estimate_com(obs.xy, obs.z_top, HistoryBatch.from_histories([history]), model.prior)
    weight = np.array([0.0, 0.0, -est.mass[0] * GRAVITY])
    hypotheses = [history]
    hypotheses += [history.plus(x, weight, np.cross(est.com[0] - x, weight), True)
                   for x in candidates]
    hypotheses += [history.plus(x, np.zeros(3), np.zeros(3), False) for x in candidates]
    batch = HistoryBatch.from_histories(hypotheses)
    C, E = len(candidates), len(evaluation)
    queries = np.vstack([evaluation[:, :2], candidates[:, :2]])
    hist_index = np.concatenate([np.zeros(E + C, dtype=int), np.repeat(np.arange(1, 2 * C + 1), E)])
    query_index = np.concatenate([np.arange(E + C), np.tile(np.arange(E), 2 * C)])
    p = model.predict_rows(obs, batch, hist_index, queries, query_index)
    now = binary_entropy(p[:E]).sum()
    p_x = p[E:E + C]
    after = binary_entropy(p[E + C:]).reshape(2 * C, E).sum(axis=1)
    return now - (p_x * after[:C] + (1 - p_x) * after[C:])


def next_best(model: AffordanceModel, obs: Observation, history: History) -> np.ndarray:
    """The graspable object point with the largest expected entropy reduction, ``(3,)`` metres."""
    region = np.flatnonzero(obs.graspable())
    order = region[farthest_point_order(obs.xy[region], N_EVALUATION)]
    evaluation = obs.points[order]
    candidates = evaluation[:N_CANDIDATES]
    gain = expected_entropy_reduction(model, obs, history, candidates, evaluation)
    return candidates[int(np.argmax(gain))].astype(float)
