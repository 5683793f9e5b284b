"""eq. 2–3: the regression returns a stored grasp's quality at its pose and decays by the known kernels."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from workers.fusion.regression import SIGMA_POSITION, SUPPORT_MIN, GraspRegressor, watson_concentration
from workers.shared.geometry import compose


def pose(position, rotvec=(0.0, 0.0, 0.0)) -> np.ndarray:
    return compose(Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(position, dtype=float))


def test_at_a_stored_pose_the_regression_returns_its_quality():
    known = np.stack([pose([0, 0, 0]), pose([0.2, 0, 0]), pose([0, 0.2, 0], [0, 0, 1.0])])
    reg = GraspRegressor(known, [0.7, 0.2, 0.9])
    np.testing.assert_allclose(reg.predict(known), [0.7, 0.2, 0.9], atol=1e-12)


@pytest.mark.parametrize("d", [0.0, 0.005, 0.01, 0.02])
def test_position_term_is_a_gaussian_of_sigma_one_centimetre(d):
    reg = GraspRegressor(pose([0, 0, 0])[None], [0.8])
    expected = 0.8 * np.exp(-d**2 / (2 * SIGMA_POSITION**2))
    assert reg.predict(pose([d, 0, 0])[None])[0] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("deg", [10.0, 26.0, 60.0])
def test_rotation_term_is_dimroth_watson_on_the_shortest_rotation(deg):
    reg = GraspRegressor(pose([0, 0, 0])[None], [1.0], support_min=0.0)
    theta = np.deg2rad(deg)
    kappa = watson_concentration(np.deg2rad(26.0))
    assert kappa == pytest.approx(9.71, abs=0.01)
    got = reg.predict(pose([0, 0, 0], [0, theta, 0])[None])[0]
    assert got == pytest.approx(np.exp(-kappa * np.sin(theta / 2) ** 2), rel=1e-9)


def test_nearest_grasp_term_caps_the_weighted_average_far_from_data():
    # two equal grasps 2 cm apart; the query 3 cm beyond one: L = 1 but the nearest term is small
    reg = GraspRegressor(np.stack([pose([0, 0, 0]), pose([0.02, 0, 0])]), [1.0, 1.0], support_min=0.0)
    got = reg.predict(pose([0.05, 0, 0])[None])[0]
    assert got == pytest.approx(np.exp(-0.03**2 / (2 * SIGMA_POSITION**2)), rel=1e-9)


def test_it_abstains_where_no_known_grasp_is_within_two_sigma_and_speaks_inside():
    reg = GraspRegressor(pose([0, 0, 0])[None], [0.0])
    assert SUPPORT_MIN == pytest.approx(np.exp(-2.0))
    got = reg.predict(np.stack([pose([0.019, 0, 0]), pose([0.021, 0, 0]), pose([0, 0, 0], [0, np.pi / 2, 0])]))
    assert got[0] == 0.0 and np.isnan(got[1]) and np.isnan(got[2])  # a known failure is information


def test_weighted_average_between_two_grasps():
    reg = GraspRegressor(np.stack([pose([0, 0, 0]), pose([0.01, 0, 0])]), [1.0, 0.0])
    w = np.exp(-np.array([0.004, 0.006]) ** 2 / (2 * SIGMA_POSITION**2))
    # L = w1 / (w1 + w2) ≈ 0.525 is below the nearest grasp's 1 · w1 ≈ 0.923, so L is returned
    assert reg.predict(pose([0.004, 0, 0])[None])[0] == pytest.approx(w[0] / w.sum(), rel=1e-9)


def test_no_known_grasps_abstains_or_without_abstention_gives_zero():
    assert np.isnan(GraspRegressor(np.zeros((0, 4, 4)), np.zeros(0)).predict(pose([0, 0, 0])[None])).all()
    assert GraspRegressor(np.zeros((0, 4, 4)), np.zeros(0), support_min=0.0).predict(pose([0, 0, 0])[None]).tolist() == [0.0]
