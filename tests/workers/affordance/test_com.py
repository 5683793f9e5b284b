"""Centre of mass and mass from wrist readings: exact readings give the exact answer."""
from __future__ import annotations

import numpy as np
import pytest

from workers.affordance.com import (
    GRAVITY,
    PhysicsPrior,
    estimate_com,
    fit_peel_curve,
    lift_com,
    usable_lifts,
)
from workers.affordance.history import History, HistoryBatch

PRIOR = PhysicsPrior(force_sigma=0.13, torque_sigma=0.006, contact_sigma=0.0015,
                     peel_intercept=-4.0, peel_slope=150.0, mass_mean=0.3, mass_std=0.15)
Z_TOP = 0.04
# a 160 × 40 mm bar's top surface at 4 mm pitch, table frame
_x, _y = np.meshgrid(np.arange(0.002, 0.16, 0.004), np.arange(0.002, 0.04, 0.004))
POINTS_XY = np.column_stack([_x.ravel(), _y.ravel()])


def lift(com: np.ndarray, grasp: np.ndarray, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact readings of a lift: F = (0, 0, −m g), τ = (c − p) × F."""
    force = np.array([0.0, 0.0, -mass * GRAVITY])
    return force, np.cross(com - grasp, force)


def history_of(com: np.ndarray, grasps: np.ndarray, mass: float,
               success: np.ndarray | None = None) -> History:
    success = np.ones(len(grasps), dtype=bool) if success is None else success
    readings = [lift(com, g, mass) if s else (np.zeros(3), np.zeros(3))
                for g, s in zip(grasps, success)]
    return History(grasps, np.array([f for f, _ in readings]).reshape(-1, 3),
                   np.array([t for _, t in readings]).reshape(-1, 3), success)


def estimate(history: History):
    return estimate_com(POINTS_XY, Z_TOP, HistoryBatch.from_histories([history]), PRIOR)


def test_one_exact_lift_recovers_a_known_centre_of_mass_and_mass():
    com = np.array([0.047, 0.023, Z_TOP / 2])
    est = estimate(history_of(com, np.array([[0.07, 0.018, Z_TOP]]), mass=0.282))
    np.testing.assert_allclose(est.com[0], com, atol=1e-12)
    assert est.mass[0] == pytest.approx(0.282)
    assert est.n_lifts[0] == 1


def test_more_lifts_shrink_the_covariance_as_one_over_k():
    com = np.array([0.05, 0.02, Z_TOP / 2])
    grasps = np.array([[0.04 + 0.01 * i, 0.02, Z_TOP] for i in range(4)])
    one, four = estimate(history_of(com, grasps[:1], 0.3)), estimate(history_of(com, grasps, 0.3))
    np.testing.assert_allclose(four.com[0], com, atol=1e-12)
    assert np.trace(four.cov[0, :2, :2]) == pytest.approx(np.trace(one.cov[0, :2, :2]) / 4,
                                                          rel=1e-6)
    assert four.mass_std[0] == pytest.approx(one.mass_std[0] / 2)
    # z is unobservable from a hanging object: mid-height, uniform over the object's height
    assert four.com[0, 2] == Z_TOP / 2 and four.cov[0, 2, 2] == pytest.approx(Z_TOP**2 / 12)


def test_noisy_lifts_land_within_their_stated_uncertainty():
    rng = np.random.default_rng(0)
    com = np.array([0.11, 0.021, Z_TOP / 2])
    grasps = np.column_stack([rng.uniform(0.09, 0.13, 8), np.full(8, 0.02), np.full(8, Z_TOP)])
    h = history_of(com, grasps, 0.48)
    noisy = History(h.position, h.force + rng.normal(0, PRIOR.force_sigma, (8, 3)),
                    h.torque + rng.normal(0, PRIOR.torque_sigma, (8, 3)), h.success)
    est = estimate(noisy)
    err = est.com[0, :2] - com[:2]
    assert err @ np.linalg.solve(est.cov[0, :2, :2], err) < 13.8  # χ²(2) at 0.999
    assert abs(est.mass[0] - 0.48) < 4 * est.mass_std[0]


def test_without_attempts_the_estimate_is_the_centroid_of_the_surface():
    est = estimate(History.empty())
    np.testing.assert_allclose(est.com[0, :2], POINTS_XY.mean(axis=0))
    assert est.mass[0] == PRIOR.mass_mean and est.mass_std[0] == PRIOR.mass_std
    assert est.n_lifts[0] == 0


def test_failures_push_the_estimate_away_from_where_the_cup_peeled():
    grasps = np.array([[0.15, 0.02, Z_TOP], [0.14, 0.02, Z_TOP]])
    est = estimate(history_of(np.zeros(3), grasps, 0.3, success=np.zeros(2, dtype=bool)))
    assert est.com[0, 0] < POINTS_XY[:, 0].mean() - 0.01
    assert est.n_lifts[0] == 0


def test_a_success_without_weight_is_not_used_as_a_lift():
    h = History(np.array([[0.05, 0.02, Z_TOP]]), np.array([[0.0, 0.0, -0.1]]), np.zeros((1, 3)),
                np.array([True]))
    assert not usable_lifts(HistoryBatch.from_histories([h]), PRIOR).any()


def test_batched_histories_are_solved_independently():
    a, b = np.array([0.03, 0.02, Z_TOP / 2]), np.array([0.12, 0.025, Z_TOP / 2])
    grasps = np.array([[0.06, 0.02, Z_TOP], [0.1, 0.02, Z_TOP]])
    batch = HistoryBatch.from_histories([history_of(a, grasps, 0.3),
                                         history_of(b, grasps[:1], 0.5)])
    com, _, n = lift_com(batch, Z_TOP / 2, 0.05, PRIOR)
    np.testing.assert_allclose(com, [a[:2], b[:2]], atol=1e-12)
    assert n.tolist() == [2, 1]


def test_peel_curve_fit_recovers_a_known_logistic():
    rng = np.random.default_rng(1)
    d = rng.uniform(0.0, 0.08, 20000)
    failed = rng.random(20000) < 1 / (1 + np.exp(-(-3.0 + 100.0 * d)))
    b0, b1 = fit_peel_curve(d, failed, seed=0)
    assert b0 == pytest.approx(-3.0, abs=0.15) and b1 == pytest.approx(100.0, rel=0.05)
    with pytest.raises(ValueError):
        fit_peel_curve(d, np.zeros_like(failed), seed=0)


def test_mass_is_the_vertical_force_and_the_reaction_convention_gives_the_same_answer():
    com = np.array([0.09, 0.015, Z_TOP / 2])
    h = history_of(com, np.array([[0.1, 0.02, Z_TOP], [0.07, 0.02, Z_TOP]]), mass=0.25)
    sideways = History(h.position, h.force + [0.3, -0.2, 0.0], h.torque, h.success)
    assert estimate(sideways).mass[0] == pytest.approx(0.25)
    reaction = estimate(History(h.position, -h.force, -h.torque, h.success))
    np.testing.assert_allclose(reaction.com[0], com, atol=1e-12)
    assert reaction.mass[0] == pytest.approx(0.25)
