"""The affordance part of the store: simulated suction dataset and the serving model.

``graspdb store build`` runs :func:`affordance_stage` (the ``"affordance"`` entry of
``models_store.stages.STAGES``), which calls :func:`write_affordance_artifacts`; the service
loads the model back with :func:`load_affordance_model`. Files, under ``<store>/affordance/``:

* ``dataset.npz`` — the simulated seed-001 §III dataset (:class:`SuctionDataset`),
* ``model.skops`` + ``model.json`` — the ``force_torque`` model fitted on all of it.

Profiles (wall time of the stage on one core of the shared two-core machine, measured):

* ``full`` — the whole §III dataset: 92 configurations × 50 attempts, 4 histories per query
  (9 s);
* ``small`` — all 92 configurations × 30 attempts, 3 histories per query (6 s);
* ``tiny`` — 3 configurations per shape (the empty one, one 1-cell, one 2-cell: 27) × 20
  attempts, 2 histories per query, 100 boosting rounds (under 1 s; tests and CI).

A store profile of another name (a custom :class:`models_store.profiles.Profile`) gets the
``small`` settings: the whole set of configurations at a few seconds' cost.

Determinism: ``dataset.npz`` and ``model.json`` are byte-identical for a seed, and so are the
model's predictions; ``model.skops`` is not byte-identical, because skops names its entries
by Python object ids.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from models_store.errors import StoreError
from models_store.suction import SuctionDataset, simulate_dataset
from workers.affordance.model import BOOSTER_PARAMS, AffordanceModel
from workers.affordance.training import fit_affordance_model

SUBDIR = "affordance"
DATASET_FILE = "dataset.npz"
PROFILES: dict[str, dict] = {
    "tiny": {"attempts_per_config": 20, "configs_per_shape": 3, "histories_per_query": 2,
             "boosting_rounds": 100},
    "small": {"attempts_per_config": 30, "configs_per_shape": None, "histories_per_query": 3,
              "boosting_rounds": BOOSTER_PARAMS["max_iter"]},
    "full": {"attempts_per_config": 50, "configs_per_shape": None, "histories_per_query": 4,
             "boosting_rounds": BOOSTER_PARAMS["max_iter"]},
}


def write_affordance_artifacts(store_dir: Path, *, profile: str, seed: int,
                               progress: bool = True) -> dict:
    """Simulate the suction dataset, fit the serving model, write both under the store.

    Parameters
    ----------
    store_dir : Path — the store directory (created if missing)
    profile : ``"tiny"``, ``"small"`` or ``"full"`` (module docstring)
    seed : int — same seed -> identical dataset arrays and predictions
    progress : bool — show a progress bar

    Returns
    -------
    dict — the manifest's ``models["affordance"]`` entry: ``profile``, ``seed``, ``variant``,
    ``configurations``, ``attempts``, ``success_rate`` and ``files`` (relative to
    ``store_dir``, POSIX separators)
    """
    if profile not in PROFILES:
        raise StoreError(f"unknown affordance profile {profile!r}; expected one of {list(PROFILES)}")
    p = PROFILES[profile]
    out = Path(store_dir) / SUBDIR
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=2, desc=f"affordance ({profile})", disable=not progress) as bar:
        bar.set_postfix_str("simulating suction attempts")
        dataset = simulate_dataset(seed, p["attempts_per_config"], p["configs_per_shape"])
        dataset.save(out / DATASET_FILE)
        bar.update()
        bar.set_postfix_str("fitting the model")
        model = fit_affordance_model(
            dataset, np.arange(dataset.n_configs), seed, per_query=p["histories_per_query"],
            booster_params={**BOOSTER_PARAMS, "max_iter": p["boosting_rounds"]})
        written = [out / DATASET_FILE, *model.save(out)]
        bar.update()
    return {
        "profile": profile,
        "seed": seed,
        "variant": model.variant,
        "configurations": dataset.n_configs,
        "attempts": int(len(dataset.attempt_success)),
        "success_rate": round(float(dataset.attempt_success.mean()), 4),
        "files": sorted(path.relative_to(store_dir).as_posix() for path in written),
    }


def affordance_stage(root: Path, config, manifest: dict, progress: bool) -> dict:
    """The store-build stage (``models_store.build.Stage``): the suction dataset and model.

    Parameters
    ----------
    root : Path — the store being built; files go under ``root/affordance/``
    config : models_store.build.BuildConfig — its profile's name picks :data:`PROFILES`
        (another name gets ``small``) and its seed seeds the simulation and the fit
    manifest : dict — the manifest so far (unused: the dataset does not depend on the catalog)
    progress : bool — show a progress bar
    """
    name = config.profile.name if config.profile.name in PROFILES else "small"
    return write_affordance_artifacts(root, profile=name, seed=config.seed, progress=progress)


def load_affordance_model(store_dir: Path) -> AffordanceModel:
    """The serving model of a store built by :func:`write_affordance_artifacts`."""
    directory = Path(store_dir) / SUBDIR
    if not directory.is_dir():
        raise StoreError(f"{store_dir} has no affordance model (build the store first)")
    return AffordanceModel.load(directory)


def load_affordance_dataset(store_dir: Path) -> SuctionDataset:
    """The simulated suction dataset a store was built with."""
    path = Path(store_dir) / SUBDIR / DATASET_FILE
    if not path.is_file():
        raise StoreError(f"{path} is missing (build the store first)")
    return SuctionDataset.load(path)
