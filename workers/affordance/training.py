"""Training sets for the affordance model from the simulated suction dataset (seed-001 §IV-B).

seed-001 builds a mini-batch entry by picking a configuration, a query attempt and k other
attempts of the same configuration as supports, successes and failures alike. So do we,
with k drawn uniformly from 0…``k_max`` (seed-001 trains at k = 5 only; a k-range lets one
model serve any k, including the k = 0 shape prior). Features are computed in each
configuration's object frame: they are invariant to the object's pose on the table
(:mod:`workers.affordance.features`), and the readings are rotated into that frame, which
is exactly what expressing all attempts in one observation's table frame would give.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models_store.suction import SensorModel, SuctionDataset, yaw_matrices
from workers.affordance.com import ComEstimate, PhysicsPrior, fit_peel_curve
from workers.affordance.features import Observation, feature_matrix
from workers.affordance.history import HistoryBatch
from workers.affordance.model import (
    ALL_GROUPS,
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
