"""eq. 4: the 7-point perturbation set and its weights."""
from __future__ import annotations

import numpy as np
import pytest

from workers.fusion.robustness import mode_delta, perturb, perturbation_set, robust
from workers.shared.geometry import compose


def test_seven_points_plus_minus_each_axis_with_weights_3_9_and_1_9():
    offsets, weights = perturbation_set(0.004)
    assert offsets.shape == (7, 3) and np.allclose(offsets[0], 0)
    assert sorted(map(tuple, offsets[1:].round(6).tolist())) == sorted(
        [(s * 0.004 * (i == 0), s * 0.004 * (i == 1), s * 0.004 * (i == 2)) for i in range(3) for s in (1, -1)])
    assert weights[0] == pytest.approx(3 / 9) and np.allclose(weights[1:], 1 / 9) and weights.sum() == pytest.approx(1)


def test_perturbations_move_the_position_only():
    T = compose(np.eye(3)[None], np.array([[0.1, 0.2, 0.3]]))
    P = perturb(T, 0.01)
    assert P.shape == (1, 7, 4, 4) and np.allclose(P[0, :, :3, :3], np.eye(3))
    assert np.allclose(np.abs(P[0, 1:, :3, 3] - [0.1, 0.2, 0.3]).sum(axis=1), 0.01)


def test_robust_value_of_a_quadratic_gains_two_ninths_delta_squared():
    delta = 0.01
    T = compose(np.eye(3)[None], np.array([[0.03, 0.0, 0.0]]))
    got = robust(lambda p: p[:, 0, 3] ** 2, T, delta)[0]
    assert got == pytest.approx(0.03**2 + 2 * delta**2 / 9, rel=1e-12)


def test_an_evaluator_that_abstains_at_some_perturbations_is_averaged_where_it_speaks():
    T = compose(np.eye(3)[None].repeat(2, axis=0), np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    # speaks at x ≤ 0 only: pose 0 is averaged over its 6 points with x ≤ 0, pose 1 abstains
    got = robust(lambda p: np.where(p[:, 0, 3] <= 0, 1.0 + p[:, 1, 3], np.nan), T, 0.01)
    assert got[0] == pytest.approx(1.0) and np.isnan(got[1])


def test_delta_zero_is_the_evaluator_itself_and_the_modes_deltas():
    T = compose(np.eye(3)[None], np.array([[0.03, 0.0, 0.0]]))
    assert robust(lambda p: p[:, 0, 3] ** 2, T, 0.0)[0] == pytest.approx(0.03**2, rel=1e-12)
    assert mode_delta("none", 0.002) == 0.0 and mode_delta("paper", 0.002) == pytest.approx(0.01)
    assert mode_delta("labeller", 0.002) == pytest.approx(0.002 * np.sqrt(4.5))  # ±√(n/(1 − W0))·σ, n = 3
