"""Exploration histories: k earlier grasp attempts, single or padded into batches.

An attempt e_i = (grasp point p_i, wrist force f_i, torque t_i, outcome o_i) as [Veres20]
§II-A defines it, in the table frame of the current observation: F is the force the object
exerts on the gripper (≈ (0, 0, −m g) while held), τ = r × F about the grasp point with r
from the grasp point to the centre of mass.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class History:
    """k attempts on one object.

    Attributes
    ----------
    position : (k, 3) float, metres, table frame — grasp points
    force : (k, 3) float, newtons, table frame
    torque : (k, 3) float, N·m, table frame, about the grasp point
    success : (k,) bool
    """

    position: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    success: np.ndarray

    @classmethod
    def empty(cls) -> History:
        z = np.zeros((0, 3))
        return cls(z, z, z, np.zeros(0, dtype=bool))

    def __len__(self) -> int:
        return len(self.success)

    def plus(self, position: np.ndarray, force: np.ndarray, torque: np.ndarray,
             success: bool) -> History:
        """This history with one more attempt appended."""
        return History(
            np.vstack([self.position, position]),
            np.vstack([self.force, force]),
            np.vstack([self.torque, torque]),
            np.append(self.success, bool(success)),
        )


@dataclass(frozen=True)
class HistoryBatch:
    """H histories padded to a common length K.

    Attributes
    ----------
    position, force, torque : (H, K, 3) float — as in :class:`History`, zero where padded
    success : (H, K) bool — False where padded
    valid : (H, K) bool — which slots hold an attempt
    """

    position: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    success: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.valid)

    @classmethod
    def from_histories(cls, histories: list[History]) -> HistoryBatch:
        H, K = len(histories), max([len(h) for h in histories] + [1])
        pos, force, torque = (np.zeros((H, K, 3)) for _ in range(3))
        success, valid = np.zeros((H, K), dtype=bool), np.zeros((H, K), dtype=bool)
        for i, h in enumerate(histories):
            k = len(h)
            pos[i, :k], force[i, :k], torque[i, :k] = h.position, h.force, h.torque
            success[i, :k], valid[i, :k] = h.success, True
        return cls(pos, force, torque, success, valid)

    @classmethod
    def from_indices(cls, position: np.ndarray, force: np.ndarray, torque: np.ndarray,
                     success: np.ndarray, index: np.ndarray) -> HistoryBatch:
        """Gather attempts ``index (H, K)`` (−1 = empty slot) from per-attempt arrays."""
        valid = index >= 0
        safe = np.where(valid, index, 0)
        keep = valid[..., None]
        return cls(
            np.where(keep, position[safe], 0.0),
            np.where(keep, force[safe], 0.0),
            np.where(keep, torque[safe], 0.0),
            success[safe] & valid,
            valid,
        )

    def take(self, rows: np.ndarray) -> HistoryBatch:
        """The histories ``rows (r,)`` (repeats allowed), as a batch of r."""
        return HistoryBatch(self.position[rows], self.force[rows], self.torque[rows],
                            self.success[rows], self.valid[rows])


class OneHistoryPredictor:
    """``predict`` of one history, for a model whose ``predict_rows`` scores a batch of them
    (the boosted :class:`workers.affordance.model.AffordanceModel`, the guided network)."""

    def predict(self, obs, history: History, queries: np.ndarray) -> np.ndarray:
        """Success probability of top-down suction grasps at ``queries (m, 2)`` given ``history``, ``(m,)``."""
        m = len(queries)
        return self.predict_rows(obs, HistoryBatch.from_histories([history]), np.zeros(m, dtype=int), queries,
                                 np.arange(m))
