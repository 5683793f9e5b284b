"""Data-driven regression of grasp success over a set of known grasps ([Brook11] §III, eq. 2–3).

Grasps g_r ∈ G_r with known success C(s|g_r, r) judge a new grasp g (TCP positions in metres,
orientations as unit quaternions, one frame) through the similarity

    N = exp(−|p − p_r|² / 2σ_p²) · exp(−κ sin²(θ/2)),   σ_p = 0.01 m, κ ≈ 9.7 (σ_θ = 26°),

θ the shortest rotation angle (a Dimroth–Watson density, scaled to 1 at a perfect match):

    L(g, r) = Σ C(s|g_r, r) N(g, g_r) / Σ N(g, g_r)                      (eq. 2)
    C(s|g, r) = min(L(g, r), C(s|g*_r, r) N(g, g*_r)),  g*_r = argmax N  (eq. 3)

Simplification, named: neighbours beyond ``cutoff`` σ_p (N < 1e-4) are dropped. Beyond the
paper: a regressor abstains (NaN) where its most similar known grasp has N < ``support_min``,
instead of voting ≈ 0 for a grasp it knows nothing about. The derivation of κ, the truncation
and the abstention: docs/methods/fusion.md § Regression.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from workers.shared.geometry import matrix_quaternions

SIGMA_POSITION = 0.01
SIGMA_ROTATION_DEG = 26.0
CUTOFF_SIGMAS = 4.3
#: Neighbours examined per query (the k nearest positions within the cutoff).
MAX_NEIGHBOURS = 64
#: N of a known grasp 2 σ_p away at the same orientation: below it a regressor has no information.
SUPPORT_MIN = float(np.exp(-2.0))


def watson_concentration(sigma_rotation_rad: float) -> float:
    """κ of the Dimroth–Watson term whose small-angle standard deviation is ``sigma_rotation_rad``."""
    return 2.0 / sigma_rotation_rad**2


@dataclass
class GraspRegressor:
    """eq. 2–3 over one set of known grasps (one representation r).

    Parameters
    ----------
    poses : (n, 4, 4) float — the known grasps G_r (hand frames at closing), any frame
    quality : (n,) float in [0, 1] — their C(s|g_r, r)
    sigma_position : float, metres
    sigma_rotation_deg : float, degrees
    support_min : float — abstain where max N is below it (0: never abstain; module text)
    """

    poses: np.ndarray
    quality: np.ndarray
    sigma_position: float = SIGMA_POSITION
    sigma_rotation_deg: float = SIGMA_ROTATION_DEG
    support_min: float = SUPPORT_MIN
    _tree: cKDTree = field(init=False, repr=False)
    _quat: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 4, 4)
        self.quality = np.asarray(self.quality, dtype=np.float64).reshape(-1)
        self._tree = cKDTree(self.poses[:, :3, 3]) if len(self.poses) else None
        self._quat = matrix_quaternions(self.poses[:, :3, :3]) if len(self.poses) else np.zeros((0, 4))

    @property
    def kappa(self) -> float:
        return watson_concentration(np.deg2rad(self.sigma_rotation_deg))

    def similarity(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """N(g, g_r) of every query with its neighbours.

        Parameters
        ----------
        query : (m, 4, 4) float, same frame as the known grasps

        Returns
        -------
        index : (m, K) int — known-grasp rows (``n`` where there is no neighbour)
        weight : (m, K) float — N(g, g_r), 0 where there is no neighbour
        """
        query = np.asarray(query, dtype=np.float64).reshape(-1, 4, 4)
        m, n = len(query), len(self.poses)
        if n == 0 or m == 0:
            return np.full((m, 1), n), np.zeros((m, 1))
        k = min(MAX_NEIGHBOURS, n)
        dist, index = self._tree.query(query[:, :3, 3], k=k,
                                       distance_upper_bound=CUTOFF_SIGMAS * self.sigma_position)
        dist, index = dist.reshape(m, k), index.reshape(m, k)
        found = index < n
        q = matrix_quaternions(query[:, :3, :3])
        dot = (self._quat[np.where(found, index, 0)] @ q[:, :, None])[..., 0]
        sin2_half = np.clip(1.0 - dot**2, 0.0, 1.0)  # sin²(θ/2) = 1 − cos²(θ/2) = 1 − (q·q_r)²
        weight = np.exp(-np.where(found, dist, 0.0) ** 2 / (2 * self.sigma_position**2) - self.kappa * sin2_half)
        return index, np.where(found, weight, 0.0)

    def predict(self, query: np.ndarray) -> np.ndarray:
        """C(s|g, r) by eq. 3 for ``query (m, 4, 4)``; ``(m,)`` in [0, 1], NaN where it abstains."""
        index, weight = self.similarity(query)
        quality = np.append(self.quality, 0.0)[index]
        total = weight.sum(axis=1)
        L = np.where(total > 0, (quality * weight).sum(axis=1) / np.where(total > 0, total, 1.0), 0.0)
        best = np.argmax(weight, axis=1)
        rows = np.arange(len(index))
        value = np.minimum(L, quality[rows, best] * weight[rows, best])
        if self.support_min > 0:
            value = np.where(weight[rows, best] >= self.support_min, value, np.nan)
        return value
