"""Session fixtures shared by all test packages.

``suction_dataset`` / ``affordance_model``: a simulated suction dataset and a model fitted on
every shape but the T (held out, so tests can check generalisation to an unseen shape), with a
reduced budget that keeps the fit near a second (the affordance tests and the build's).

``tiny_store`` is a real store built by the real pipeline (``graspdb store build --profile
tiny``) at ``models_store/data/tiny`` (git-ignored; ``GRASPDB_STORE`` overrides it), reused
while it verifies and holds every model stage, so a developer's second test run does not
rebuild it; a fresh clone (CI) builds it once per run.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from models_store.build.affordance import fit_affordance_model
from models_store.build.suction import SHAPE_NAMES, SuctionDataset, simulate_dataset
from tests.integration.servers import tiny_store_path
from workers.affordance.model import BOOSTER_PARAMS, AffordanceModel


@pytest.fixture(scope="session")
def tiny_store() -> Path:
    """Directory of the verified tiny store (built on first use)."""
    return tiny_store_path()


HELD_OUT_SHAPE = "T"


@pytest.fixture(scope="session")
def suction_dataset() -> SuctionDataset:
    return simulate_dataset(seed=0, attempts_per_config=30)


@pytest.fixture(scope="session")
def held_out_configs(suction_dataset) -> np.ndarray:
    return np.flatnonzero(suction_dataset.config_shape == SHAPE_NAMES.index(HELD_OUT_SHAPE))


@pytest.fixture(scope="session")
def affordance_model(suction_dataset, held_out_configs) -> AffordanceModel:
    train = np.setdiff1d(np.arange(suction_dataset.n_configs), held_out_configs)
    return fit_affordance_model(suction_dataset, train, seed=0, per_query=2,
                                booster_params={**BOOSTER_PARAMS, "max_iter": 120})
