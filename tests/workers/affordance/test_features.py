"""Per-point features: shape descriptors of a known rectangle, guided pooling, invariance."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.suction import SHAPES, yaw_matrices
from workers.affordance.com import PhysicsPrior
from workers.affordance.features import (
    GROUPS,
    PHYSICS_FEATURES,
    QUERY_FEATURES,
    SUPPORT_FEATURES,
    Observation,
    feature_matrix,
)
from workers.affordance.history import History, HistoryBatch

PRIOR = PhysicsPrior(force_sigma=0.13, torque_sigma=0.006, contact_sigma=0.0015,
                     peel_intercept=-4.0, peel_slope=150.0, mass_mean=0.3, mass_std=0.15)
RECT = Observation(SHAPES["straight"].top_points())  # 160 × 40 mm, 4 mm pitch, z = 40 mm


def column(X: np.ndarray, group_names: tuple[str, ...], name: str) -> np.ndarray:
    names = [n for g in group_names for n in GROUPS[g]]
    return X[:, names.index(name)]


def test_rectangle_descriptors_are_its_geometry():
    assert RECT.spacing == pytest.approx(0.004)
    assert RECT.area == pytest.approx(0.16 * 0.04)
    assert RECT.z_top == pytest.approx(0.04)
    # principal standard deviations of a uniform 160 × 40 mm rectangle: L / √12
    np.testing.assert_allclose(RECT.sigma, [0.16 / np.sqrt(12), 0.04 / np.sqrt(12)], rtol=0.01)
    d = RECT.edge_distance(np.array([[0.08, 0.02], [0.002, 0.018], [0.08, 0.1]]))
    assert d[0] == pytest.approx(0.02, abs=0.001)
    assert d[1] == pytest.approx(0.002, abs=0.001)
    assert d[2] < 0  # off the object


def test_boundary_is_the_outline_and_graspable_is_the_inner_strip():
    b = RECT.boundary
    on_edge = (b[:, 0] < 0.004) | (b[:, 0] > 0.156) | (b[:, 1] < 0.004) | (b[:, 1] > 0.036)
    assert on_edge.all() and len(b) == 2 * (40 + 10) - 4
    inner = RECT.xy[RECT.graspable()]
    assert np.abs(inner[:, 1] - 0.02).max() <= 0.008 + 1e-9


def test_hole_of_the_d_shape_counts_as_edge():
    obs = Observation(SHAPES["d"].top_points())
    hole_centre = np.array([[0.06, 0.06]])  # cell (1, 1) is the d's hole
    assert obs.edge_distance(hole_centre)[0] < 0
    assert obs.edge_distance(np.array([[0.06, 0.085]]))[0] == pytest.approx(0.005, abs=0.0025)


def positive_negative_history() -> History:
    return History(
        position=np.array([[0.04, 0.02, 0.04], [0.14, 0.02, 0.04], [0.12, 0.02, 0.04]]),
        force=np.array([[0.0, 0.0, -2.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        torque=np.array([[0.0, -0.02, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        success=np.array([True, False, False]),
    )


def features(obs: Observation, history: History, queries: np.ndarray) -> np.ndarray:
    return feature_matrix(obs, HistoryBatch.from_histories([history]), np.zeros(len(queries), int),
                          queries, np.arange(len(queries)), PRIOR, ("query", "support", "physics"))


def test_supports_are_pooled_by_outcome_and_measured_from_the_query():
    q = np.array([[0.04, 0.02], [0.13, 0.02]])
    X = features(RECT, positive_negative_history(), q)
    groups = ("query", "support", "physics")
    assert column(X, groups, "k").tolist() == [3, 3]
    assert column(X, groups, "pos_n").tolist() == [1, 1] and column(X, groups, "neg_n").tolist() == [2, 2]
    np.testing.assert_allclose(column(X, groups, "pos_d_min"), [0.0, 0.09])
    np.testing.assert_allclose(column(X, groups, "neg_d_min"), [0.08, 0.01])
    np.testing.assert_allclose(column(X, groups, "neg_d_mean"), [0.09, 0.01])
    # the one lift: F = −2 N, τ_y = −0.02 N·m → the centre of mass 1 cm to the −x side of it
    np.testing.assert_allclose(column(X, groups, "com_d"), [0.01, 0.10], atol=1e-9)


def test_empty_history_leaves_the_support_classes_missing():
    X = features(RECT, History.empty(), np.array([[0.08, 0.02]]))
    groups = ("query", "support", "physics")
    assert column(X, groups, "k")[0] == 0
    assert np.isnan(column(X, groups, "pos_d_min")[0]) and np.isnan(column(X, groups, "neg_d_mean")[0])
    assert X.shape[1] == len(QUERY_FEATURES) + len(SUPPORT_FEATURES) + len(PHYSICS_FEATURES)


def test_features_do_not_change_when_the_object_moves_on_the_table():
    R = yaw_matrices(np.array(2.1))
    t = np.array([0.3, -0.2, 0.0])
    move = lambda p: p @ R.T + t
    h = positive_negative_history()
    moved = History(move(h.position), h.force @ R.T, h.torque @ R.T, h.success)
    q = RECT.points[::7]
    X = features(RECT, h, q[:, :2])
    Y = features(Observation(move(RECT.points)), moved, move(q)[:, :2])
    np.testing.assert_allclose(np.nan_to_num(X, nan=-1), np.nan_to_num(Y, nan=-1), atol=1e-7)
