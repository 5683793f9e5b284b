"""Store stage ``affordance``: the simulated suction dataset and the model fitted on it ([Veres20] §III, §IV-B).

A mini-batch entry is a configuration, a query attempt and k other attempts of the same
configuration as supports (k uniform in 0…``k_max``, so one model serves any k, the k = 0 shape
prior included), computed in each configuration's object frame. The stage writes
``<store>/affordance/dataset.npz`` and the served ``force_torque`` model (its loader:
workers.affordance.artifacts); profiles: docs/methods/affordance.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from models_store.build.suction import SensorModel, SuctionDataset, simulate_dataset, yaw_matrices
from models_store.errors import StoreError
from workers.affordance.artifacts import SUBDIR
from workers.affordance.com import ComEstimate, PhysicsPrior, fit_peel_curve
from workers.affordance.features import Observation, feature_matrix
from workers.affordance.history import HistoryBatch
from workers.affordance.model import (
    ALL_GROUPS,
    BOOSTER_PARAMS,
    VARIANTS,
    AffordanceModel,
    fit_booster,
    n_columns,
)

K_MAX = 8
HISTORIES_PER_QUERY = 4


@dataclass(frozen=True)
class ConfigFrame:
    """One configuration's observation and attempts in its object frame.

    Attributes
    ----------
    config : int
    obs : Observation — the top surface, object frame
    position : (n, 3) float, metres — commanded grasp points
    force, torque : (n, 3) float — readings rotated into the object frame
    success : (n,) bool
    """

    config: int
    obs: Observation
    position: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    success: np.ndarray

    def batch(self, supports: np.ndarray) -> HistoryBatch:
        """Histories of attempt indices ``supports (H, K)`` (−1 = empty slot)."""
        return HistoryBatch.from_indices(self.position, self.force, self.torque, self.success,
                                         supports)


def config_frame(dataset: SuctionDataset, config: int) -> ConfigFrame:
    """The object-frame view of one configuration of ``dataset``."""
    idx = dataset.attempts_of(config)
    Rt = np.swapaxes(yaw_matrices(dataset.attempt_yaw[idx]), -1, -2)
    return ConfigFrame(
        config=config,
        obs=Observation(dataset.shape(config).top_points()),
        position=dataset.attempt_grasp[idx],
        force=np.einsum("nij,nj->ni", Rt, dataset.attempt_force[idx]),
        torque=np.einsum("nij,nj->ni", Rt, dataset.attempt_torque[idx]),
        success=dataset.attempt_success[idx],
    )


def fit_physics_prior(dataset: SuctionDataset, configs: np.ndarray, seed: int) -> PhysicsPrior:
    """Sensor noise from the dataset's sensor model; peel curve and mass prior from ``configs``."""
    sensor = SensorModel(**dataset.parameters["sensor"])
    attempts = np.flatnonzero(np.isin(dataset.attempt_config, configs))
    com = dataset.config_com[dataset.attempt_config[attempts], :2]
    distance = np.linalg.norm(dataset.attempt_grasp[attempts, :2] - com, axis=1)
    b0, b1 = fit_peel_curve(distance, ~dataset.attempt_success[attempts], seed)
    masses = dataset.config_mass[configs]
    return PhysicsPrior(
        force_sigma=sensor.force_sigma,
        torque_sigma=sensor.torque_sigma,
        contact_sigma=sensor.contact_sigma,
        peel_intercept=b0,
        peel_slope=b1,
        mass_mean=float(masses.mean()),
        mass_std=float(masses.std()),
    )


def random_supports(n_attempts: int, per_query: int, k_max: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Training rows: each attempt as query ``per_query`` times with k ~ U{0…k_max} others.

    Returns
    -------
    query : (r,) int — attempt index of each row's query
    supports : (r, k_max) int — support attempt indices, −1 padded; never the query itself
    """
    k_max = min(k_max, n_attempts - 1)
    query = np.repeat(np.arange(n_attempts), per_query)
    order = np.argsort(rng.random((len(query), n_attempts)), axis=1)
    order = np.where(order == query[:, None], -1, order)
    # drop the query from each permutation, then keep the first k
    order = np.stack([row[row >= 0] for row in order])[:, :k_max]
    k = rng.integers(0, k_max + 1, len(query))
    return query, np.where(np.arange(k_max)[None] < k[:, None], order, -1)


def nested_supports(n_attempts: int, k_max: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Evaluation order: per query attempt, a random order of the other attempts.

    Returns
    -------
    query : (n,) int — every attempt once
    order : (n, k_max) int — the supports for k are ``order[:, :k]`` (nested in k)
    """
    query = np.arange(n_attempts)
    order = np.argsort(rng.random((n_attempts, n_attempts)), axis=1)
    order = np.stack([row[row != q] for q, row in zip(query, order)])
    return query, order[:, :k_max]


def frame_features(frame: ConfigFrame, query: np.ndarray, supports: np.ndarray,
                   prior: PhysicsPrior, groups: tuple[str, ...] = ALL_GROUPS,
                   estimate: ComEstimate | None = None) -> np.ndarray:
    """Feature rows for queries ``(r,)`` with supports ``(r, K)`` of one configuration.

    ``estimate`` may pass the :func:`~workers.affordance.com.estimate_com` of those supports.
    """
    return feature_matrix(frame.obs, frame.batch(supports), np.arange(len(query)),
                          frame.position[:, :2], query, prior, groups, estimate)


def training_set(frames: list[ConfigFrame], prior: PhysicsPrior, seed: int,
                 per_query: int = HISTORIES_PER_QUERY, k_max: int = K_MAX,
                 groups: tuple[str, ...] = ALL_GROUPS) -> tuple[np.ndarray, np.ndarray]:
    """Features ``X (r, f)`` and outcomes ``y (r,)`` over the configurations ``frames``."""
    X, y = [], []
    for frame in frames:
        rng = np.random.default_rng([seed, frame.config])
        query, supports = random_supports(len(frame.success), per_query, k_max, rng)
        X.append(frame_features(frame, query, supports, prior, groups))
        y.append(frame.success[query])
    return np.vstack(X), np.concatenate(y)


def fit_variants(dataset: SuctionDataset, configs: np.ndarray, seed: int,
                 variants: tuple[str, ...] = tuple(VARIANTS),
                 per_query: int = HISTORIES_PER_QUERY, k_max: int = K_MAX,
                 booster_params: dict | None = None,
                 frames: list[ConfigFrame] | None = None) -> dict[str, AffordanceModel]:
    """Fit several variants on the configurations ``configs`` of ``dataset``.

    They share one physics prior and one training set (each variant's features lead the
    full matrix, so a variant fits on its leading columns), which is what makes the §IV-C
    comparison fair: same rows, same supports, only the information differs.
    ``frames`` may pass precomputed :func:`config_frame` views of ``configs``.
    """
    prior = fit_physics_prior(dataset, configs, seed)
    frames = frames if frames is not None else [config_frame(dataset, c) for c in configs]
    X, y = training_set(frames, prior, seed, per_query, k_max)
    return {v: AffordanceModel(v, fit_booster(X[:, : n_columns(v)], y, seed, booster_params), prior)
            for v in variants}


def fit_affordance_model(dataset: SuctionDataset, configs: np.ndarray, seed: int,
                         variant: str = "force_torque", per_query: int = HISTORIES_PER_QUERY,
                         k_max: int = K_MAX, booster_params: dict | None = None,
                         frames: list[ConfigFrame] | None = None) -> AffordanceModel:
    """Fit one variant on the configurations ``configs`` of ``dataset`` (see :func:`fit_variants`)."""
    return fit_variants(dataset, configs, seed, (variant,), per_query, k_max, booster_params,
                        frames)[variant]


DATASET_FILE = "dataset.npz"


PROFILES: dict[str, dict] = {
    "tiny": {"attempts_per_config": 20, "configs_per_shape": 3, "histories_per_query": 2,
             "boosting_rounds": 100},
    "small": {"attempts_per_config": 30, "configs_per_shape": None, "histories_per_query": 3,
              "boosting_rounds": BOOSTER_PARAMS["max_iter"]},
    "full": {"attempts_per_config": 50, "configs_per_shape": None, "histories_per_query": 4,
             "boosting_rounds": BOOSTER_PARAMS["max_iter"]},
    "large": {"attempts_per_config": 50, "configs_per_shape": None, "histories_per_query": 4,
              "boosting_rounds": BOOSTER_PARAMS["max_iter"]},
}


def write_affordance_artifacts(store_dir: Path, *, profile: str, seed: int,
                               progress: bool = True) -> dict:
    """Simulate the suction dataset, fit the serving model, write both under the store.

    Parameters
    ----------
    store_dir : Path — the store directory (created if missing)
    profile : ``"tiny"``, ``"small"``, ``"full"`` or ``"large"`` (:data:`PROFILES`, docs/methods/affordance.md)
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
    """The store-build stage (``models_store.build.pipeline.Stage``): the suction dataset and model.

    Parameters
    ----------
    root : Path — the store being built; files go under ``root/affordance/``
    config : models_store.build.pipeline.BuildConfig — its profile's name picks :data:`PROFILES`
        (another name gets ``small``) and its seed seeds the simulation and the fit
    manifest : dict — the manifest so far (unused: the dataset does not depend on the catalog)
    progress : bool — show a progress bar
    """
    name = config.profile.name if config.profile.name in PROFILES else "small"
    return write_affordance_artifacts(root, profile=name, seed=config.seed, progress=progress)


def load_affordance_dataset(store_dir: Path) -> SuctionDataset:
    """The simulated suction dataset a store was built with."""
    path = Path(store_dir) / SUBDIR / DATASET_FILE
    if not path.is_file():
        raise StoreError(f"{path} is missing (build the store first)")
    return SuctionDataset.load(path)
