"""Exploration histories: appending, padding into batches, gathering by index."""
from __future__ import annotations

import numpy as np

from workers.affordance.history import History, HistoryBatch


def attempt(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    return np.full(3, i, float), np.array([0, 0, -i], float), np.array([i, -i, 0], float), i % 2 == 0


def test_plus_appends_one_attempt_and_leaves_the_original():
    h = History.empty().plus(*attempt(1)).plus(*attempt(2))
    assert len(h) == 2 and h.success.tolist() == [False, True]
    assert h.force[1].tolist() == [0, 0, -2]
    assert len(History.empty()) == 0


def test_batch_pads_shorter_histories_with_invalid_slots():
    long = History.empty().plus(*attempt(1)).plus(*attempt(2)).plus(*attempt(3))
    batch = HistoryBatch.from_histories([History.empty(), long])
    assert batch.valid.tolist() == [[False] * 3, [True] * 3]
    assert batch.position.shape == (2, 3, 3) and not batch.position[0].any()
    assert batch.success[1].tolist() == [False, True, False]
    # all-empty batches keep one (invalid) slot so shapes stay (H, K ≥ 1, 3)
    assert HistoryBatch.from_histories([History.empty()]).valid.shape == (1, 1)


def test_from_indices_gathers_attempts_and_blanks_empty_slots():
    pos = np.arange(12, dtype=float).reshape(4, 3)
    success = np.array([True, False, True, True])
    batch = HistoryBatch.from_indices(pos, -pos, 2 * pos, success, np.array([[2, 0, -1], [3, -1, -1]]))
    assert batch.valid.tolist() == [[True, True, False], [True, False, False]]
    assert batch.position[0, 0].tolist() == pos[2].tolist() and not batch.position[0, 2].any()
    assert batch.success.tolist() == [[True, True, False], [True, False, False]]
    taken = batch.take(np.array([1, 1]))
    assert taken.position[:, 0].tolist() == [pos[3].tolist()] * 2
