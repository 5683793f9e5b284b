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

from graspdb.settings import Settings
from models_store.build.affordance import fit_affordance_model
from models_store.build.suction import SHAPE_NAMES, SuctionDataset, simulate_dataset
from tests.integration.servers import store_is_current, tiny_store_path
from workers.affordance.model import BOOSTER_PARAMS, AffordanceModel


def pytest_collection_modifyitems(config, items) -> None:
    """The tests marked ``slow(seconds=…)`` first, dealt out over the xdist workers' shares.

    ``make test`` runs ``-n auto --dist worksteal``: each of the n workers starts on its n-th of
    the collection and steals from the end of the others' when it runs dry. The slow tests go
    to the front of the shares, longest first each to the share with the least slow time, so
    none of them is left to end the run alone on one worker.
    """
    workers = int(getattr(config, "workerinput", {}).get("workercount", 1))
    if workers < 2:
        return
    slow = sorted((i for i in items if i.get_closest_marker("slow")),
                  key=lambda i: -i.get_closest_marker("slow").kwargs.get("seconds", 0))
    rest = [i for i in items if not i.get_closest_marker("slow")]
    shares, loads = [[] for _ in range(workers)], [0.0] * workers
    for item in slow:
        k = loads.index(min(loads))
        shares[k].append(item)
        loads[k] += item.get_closest_marker("slow").kwargs.get("seconds", 0)
    remaining = len(items)
    for k, share in enumerate(shares):  # the scheduler's first split: what is left // workers left
        size, remaining = remaining // (workers - k), remaining - remaining // (workers - k)
        while len(share) < size and rest:
            share.append(rest.pop(0))
    if not store_is_current(Settings().store_path("tiny")):
        # A fresh clone: the first share's first test builds the tiny store (a minute); the others
        # begin with the tests that do not read it instead of waiting for it.
        for share in shares[1:]:
            share.sort(key=lambda i: "tiny_store" in i.fixturenames)
    items[:] = [i for share in shares for i in share] + rest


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
