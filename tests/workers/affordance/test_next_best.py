"""Next best attempt: expected reduction of the success uncertainty, checked against its formula."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.affordance import config_frame
from workers.affordance.com import GRAVITY, estimate_com
from workers.affordance.history import History, HistoryBatch
from workers.affordance.next_best import (
    binary_entropy,
    expected_entropy_reduction,
    farthest_point_order,
    next_best,
)


def test_binary_entropy_known_values():
    np.testing.assert_allclose(binary_entropy(np.array([0.5, 0.0, 1.0])), [np.log(2), 0.0, 0.0],
                               atol=1e-9)


def test_farthest_point_order_starts_central_and_spreads_out():
    xy = np.column_stack([np.arange(5.0), np.zeros(5)])
    assert farthest_point_order(xy, 3).tolist() == [2, 0, 4]
    assert len(farthest_point_order(xy, 99)) == 5


def test_gain_matches_the_formula_for_one_candidate(affordance_model, suction_dataset):
    frame = config_frame(suction_dataset, 30)
    obs = frame.obs
    history = History(frame.position[:2], frame.force[:2], frame.torque[:2], frame.success[:2])
    evaluation = obs.points[obs.graspable()][::5]
    candidate = evaluation[3:4]
    gain = expected_entropy_reduction(affordance_model, obs, history, candidate, evaluation)[0]

    est = estimate_com(obs.xy, obs.z_top, HistoryBatch.from_histories([history]),
                       affordance_model.prior)
    weight = np.array([0.0, 0.0, -est.mass[0] * GRAVITY])
    x = candidate[0]
    success = history.plus(x, weight, np.cross(est.com[0] - x, weight), True)
    failure = history.plus(x, np.zeros(3), np.zeros(3), False)
    U = lambda h: binary_entropy(affordance_model.predict(obs, h, evaluation[:, :2])).sum()
    p_x = affordance_model.predict(obs, history, candidate[:, :2])[0]
    expected = U(history) - (p_x * U(success) + (1 - p_x) * U(failure))
    assert gain == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_next_best_is_a_graspable_object_point(affordance_model, suction_dataset):
    frame = config_frame(suction_dataset, 60)
    obs = frame.obs
    for k in (0, 3):
        h = History(frame.position[:k], frame.force[:k], frame.torque[:k], frame.success[:k])
        x = next_best(affordance_model, obs, h)
        match = np.flatnonzero(np.all(obs.points == x, axis=1))
        assert len(match) == 1 and obs.graspable()[match[0]]
