"""``graspdb eval affordance``: the two CV protocols and the exploration loop."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.evals.affordance import (
    K_EVAL,
    NEW_SHAPES,
    config_truth,
    explore,
    find_config,
    make_target,
    new_shape_frames,
    object_folds,
    perturbed_readings,
    stratified_folds,
    within_auroc,
)
from models_store.build.affordance import config_frame, fit_affordance_model, frame_features, nested_supports
from models_store.build.suction import GRAVITY, SHAPE_NAMES, simulate_dataset
from workers.affordance.features import feature_matrix
from workers.affordance.history import HistoryBatch
from workers.affordance.model import ALL_GROUPS, BOOSTER_PARAMS


@pytest.fixture(scope="module")
def dataset():
    return simulate_dataset(seed=0, attempts_per_config=10)


@pytest.fixture(scope="module")
def model(dataset):
    train = np.flatnonzero(dataset.config_shape != SHAPE_NAMES.index("T"))
    return fit_affordance_model(dataset, train, seed=0, per_query=1,
                                booster_params={**BOOSTER_PARAMS, "max_iter": 30})


def test_stratified_folds_split_configurations_and_balance_shapes(dataset):
    folds = stratified_folds(dataset, 5, seed=0)
    assert sorted(np.concatenate(folds).tolist()) == list(range(dataset.n_configs))
    for test in folds:
        # every shape has ≥ 5 configurations, so every fold sees every shape (seen objects)
        assert set(dataset.config_shape[test].tolist()) == set(range(9))


def test_object_folds_hold_out_whole_shapes_two_at_a_time(dataset):
    folds = object_folds(dataset, 5, seed=0)
    shapes = [set(dataset.config_shape[test].tolist()) for test in folds]
    assert [len(s) for s in shapes] == [2, 2, 2, 2, 1]
    assert set().union(*shapes) == set(range(9))
    for test, held in zip(folds, shapes):
        assert sorted(test.tolist()) == np.flatnonzero(np.isin(dataset.config_shape, list(held))).tolist()


def test_exploration_reports_every_step_and_random_is_seeded(model, dataset):
    c = find_config(dataset, "T", 1)
    target = make_target(dataset, config_frame(dataset, c), seed=0)
    runs = [explore(model, target, "random", K_EVAL, np.random.default_rng(1),
                    np.random.default_rng(2)) for _ in range(2)]
    assert runs[0]["map_error"].shape == (K_EVAL + 1,)
    for key in runs[0]:
        np.testing.assert_array_equal(runs[0][key], runs[1][key])
    assert 0.0 <= runs[0]["chosen_success"].min() <= runs[0]["chosen_success"].max() <= 1.0


def test_within_auroc_averages_configurations_with_both_outcomes():
    labels = [np.array([0, 1, 1, 0]), np.array([1, 1, 1]), np.array([0, 1])]
    scores = [np.array([0.1, 0.9, 0.2, 0.3]), np.array([0.5, 0.4, 0.3]), np.array([0.8, 0.2])]
    # 0.75 (3 of 4 pairs ordered), the all-success configuration skipped, 0.0
    assert within_auroc(labels, scores) == pytest.approx(0.375)
    assert np.isnan(within_auroc(labels[1:2], scores[1:2]))


def test_truth_is_the_simulators_probability_and_the_rate_its_mean(dataset):
    frame = config_frame(dataset, find_config(dataset, "L", 0))
    truth = config_truth(dataset, frame, seed=0)
    assert truth.at_attempts.shape == (len(frame.success),)
    assert np.all((truth.at_region >= 0) & (truth.at_region <= 1))
    assert truth.rate == pytest.approx(truth.at_region.mean())
    assert truth.rate > 0.9  # an empty L holds almost anywhere on its graspable region


def test_reading_errors_are_what_their_names_say(dataset):
    c = find_config(dataset, "S", 1)
    frame = config_frame(dataset, c)
    idx = dataset.attempts_of(c)
    rng = lambda: np.random.default_rng(5)  # noqa: E731
    pos, force, torque = perturbed_readings(frame, dataset, "position", 10.0, rng())
    shift = (pos - frame.position)[:, :2] * 1000
    assert 3 < shift.std() < 20 and np.all(pos[:, 2] == frame.position[:, 2])
    np.testing.assert_array_equal(force, frame.force)
    _, force, torque = perturbed_readings(frame, dataset, "τ negated", 0.0, rng())
    np.testing.assert_array_equal(torque, -frame.torque)
    np.testing.assert_array_equal(force, frame.force)
    _, force, _ = perturbed_readings(frame, dataset, "not re-expressed", 0.0, rng())
    np.testing.assert_array_equal(force, dataset.attempt_force[idx])
    _, force, _ = perturbed_readings(frame, dataset, "during the lift", 0.0, rng())
    held = frame.success
    np.testing.assert_allclose(force[held, 2] / frame.force[held, 2],
                               1 + dataset.attempt_lift_accel[idx][held] / GRAVITY)
    pos, force, _ = perturbed_readings(frame, dataset, "yaw", 10.0, rng())
    # a rigid turn about the centroid: distances to it are kept, |F| too
    centre = frame.obs.centre
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2] - centre, axis=1),
                               np.linalg.norm(frame.position[:, :2] - centre, axis=1))
    np.testing.assert_allclose(np.linalg.norm(force, axis=1), np.linalg.norm(frame.force, axis=1))


def test_negating_both_readings_changes_no_prediction(model, dataset):
    frame = config_frame(dataset, find_config(dataset, "T", 2))
    query, order = nested_supports(len(frame.success), K_EVAL, np.random.default_rng(0))
    X = [feature_matrix(frame.obs, HistoryBatch.from_indices(frame.position, sign * frame.force,
                                                             sign * frame.torque, frame.success, order),
                        np.arange(len(query)), frame.position[:, :2], query, model.prior, ALL_GROUPS)
         for sign in (1.0, -1.0)]
    np.testing.assert_allclose(model.predict_features(X[1]), model.predict_features(X[0]), atol=1e-12)
    np.testing.assert_allclose(model.predict_features(X[0]),
                               model.predict_features(frame_features(frame, query, order, model.prior)))


def test_new_shapes_are_outside_the_nine_and_simulated_in_their_object_frame():
    frames = new_shape_frames(seed=0, attempts=6)
    assert not {s.name for s in NEW_SHAPES} & set(SHAPE_NAMES)
    assert len(frames) == 2 * (1 + 5 + 10)  # five cells each: every 0, 1 and 2-cell fill
    for shape, filled, frame in frames:
        assert (shape.cell_index(frame.position[:, :2]) >= 0).all()
        held = frame.success
        # readings of a lift are the weight of that configuration, in the object frame
        assert np.all(frame.force[held, 2] < -0.5)
