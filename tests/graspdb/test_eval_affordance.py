"""``graspdb eval affordance``: the two CV protocols and the exploration loop."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.evals.affordance import (
    K_EVAL,
    explore,
    find_config,
    make_target,
    object_folds,
    stratified_folds,
)
from models_store.build.affordance import config_frame, fit_affordance_model
from models_store.build.suction import SHAPE_NAMES, simulate_dataset
from workers.affordance.model import BOOSTER_PARAMS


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
