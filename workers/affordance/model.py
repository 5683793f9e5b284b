"""The history-conditioned suction affordance model and its three seed-001 §IV-C variants.

How it maps to seed-001's guided network (§II-C, Fig. 1)
--------------------------------------------------------
==================================  ===================================================
seed-001 (CNN, end to end)          here
==================================  ===================================================
visual query encoder (11×11×64      ``query`` features per object point: edge distance,
grid of the query image)            centroid distance, principal-axis coordinates, local
                                    occupancy (:func:`~workers.affordance.features.query_features`)
visual exploration encoder +        each support is described *at its grasp point* (its
late fusion (grasp mask × support   edge distance, centroid distance) and *relative to the
feature map → one 64-d vector)      query point* (distance, Gaussian kernel weights)
physical exploration encoder        ``physics`` features: instead of an MLP on raw readings,
(MLP on the force/torque)           the centre of mass and mass solved from τ = r × F
                                    (:mod:`workers.affordance.com`) and the gravity moment
                                    a grasp at the query would have to hold
split by outcome, average per       every support descriptor is pooled separately over the
class → positive and negative       successes and the failures (count, mean, min, kernel
representations                     sum, class centroid); an empty class is NaN, where
                                    seed-001 zeroes the representation
tile and merge with the query by    the booster's trees split jointly on query, positive,
1-d convolutions, decode, σ         negative and physics columns of each row: the fusion
                                    and decoder, trained with seed-001 eq. 1
==================================  ===================================================

So the model conditions on the attempts exactly as the guided network does — one positive
and one negative representation, pooled over the supports and fused with each query point's
own features — with the learned encoders replaced by explicit descriptors. Why: seed-001
learns from 2,868 real images; our observation is an exactly known top surface, so what the
CNN would have to learn from pixels (how far the query is from a success, where it sits on
the shape) can be written down, and what is left is a small tabular problem (≈ 50 features,
≈ 20k rows). On that, gradient boosting is the strong, fast and deterministic choice: it
fits in seconds on two cores, handles the missing classes (NaN) natively and needs no torch
(not installed; it would add gigabytes for no gain at this size). The physics branch is
solved rather than learned because the relation is known exactly (seed-001 hopes the MLP
finds it); the learner still decides how much to trust it.

Learner: scikit-learn's HistGradientBoostingClassifier, binary cross-entropy (seed-001
eq. 1, ``loss="log_loss"``), explicit ``random_state`` and no early stopping, so a fit is
reproducible. seed-001 trains at k = 5; here each training row draws k ∈ {0…8}
(:mod:`models_store.build.affordance`), so one model serves every k and k = 0 falls back to
the learned shape prior (seed-001's Fig. 8 zeroes the support representations instead).

Variants (seed-001 §IV-C): ``baseline`` — query features only (no history);
``image`` — plus the positive/negative support pooling (positions and outcomes);
``force_torque`` — plus the physics of the wrist readings. The service uses
``force_torque``.

The booster runs on one OpenMP thread: on the shared two-core machine OpenMP's spinning
threads made a fit 20× slower than one thread; parallelism comes from processes (Celery
workers, one per core) instead.

The fitted model is saved without pickle: the booster as ``model.skops`` (loaded with an
explicit list of trusted types) and everything else as ``model.json``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import sklearn
import skops.io as sio
from sklearn.ensemble import HistGradientBoostingClassifier
from threadpoolctl import ThreadpoolController

from models_store.errors import StoreError
from workers.affordance.com import ComEstimate, PhysicsPrior
from workers.affordance.features import GROUPS, Observation, feature_matrix
from workers.affordance.history import History, HistoryBatch

VARIANTS: dict[str, tuple[str, ...]] = {
    "baseline": ("query",),
    "image": ("query", "support"),
    "force_torque": ("query", "support", "physics"),
}
ALL_GROUPS = VARIANTS["force_torque"]
BOOSTER_PARAMS = {
    "max_iter": 300,
    "learning_rate": 0.06,
    "max_leaf_nodes": 31,
    "min_samples_leaf": 40,
    "l2_regularization": 1.0,
    "early_stopping": False,
}
FORMAT = "graspdb-affordance-1"
TRUSTED_TYPES = ("sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",)
MODEL_FILE, META_FILE = "model.skops", "model.json"


@cache
def _threadpools() -> ThreadpoolController:
    """The process's thread pools, inspected once (each inspection scans the loaded libraries,
    ~5 ms, which would dominate a prediction of a few hundred rows)."""
    return ThreadpoolController()


def one_openmp_thread():
    """Context in which the booster runs on one OpenMP thread (module docstring)."""
    return _threadpools().limit(limits=1, user_api="openmp")


def n_columns(variant: str) -> int:
    """Width of a variant's feature matrix (its groups lead the full matrix, in order)."""
    return sum(len(GROUPS[g]) for g in VARIANTS[variant])


def fit_booster(X: np.ndarray, y: np.ndarray, seed: int,
                params: dict | None = None) -> HistGradientBoostingClassifier:
    """Fit the gradient-boosted classifier on feature rows ``X (r, f)`` and outcomes ``y (r,)``."""
    booster = HistGradientBoostingClassifier(
        loss="log_loss", random_state=seed, **(params or BOOSTER_PARAMS))
    with one_openmp_thread():
        return booster.fit(X, y)


@dataclass
class AffordanceModel:
    """A fitted affordance model: booster, variant and the physics prior of its features."""

    variant: str
    booster: HistGradientBoostingClassifier
    prior: PhysicsPrior

    @property
    def groups(self) -> tuple[str, ...]:
        return VARIANTS[self.variant]

    @property
    def feature_names(self) -> list[str]:
        return [name for g in self.groups for name in GROUPS[g]]

    def predict_rows(self, obs: Observation, batch: HistoryBatch, hist_index: np.ndarray,
                     queries: np.ndarray, query_index: np.ndarray,
                     estimate: ComEstimate | None = None) -> np.ndarray:
        """Success probability for (history, query) rows, ``(r,)`` (see ``feature_matrix``)."""
        if len(query_index) == 0:
            return np.zeros(0)
        return self.predict_features(feature_matrix(obs, batch, hist_index, queries, query_index,
                                                    self.prior, self.groups, estimate))

    def predict_features(self, X: np.ndarray) -> np.ndarray:
        """Success probability of feature rows ``X (r, f)`` (``f`` ≥ this variant's columns).

        Rows of the full feature matrix work for every variant: its groups lead, in order.
        """
        with one_openmp_thread():
            return self.booster.predict_proba(X[:, : n_columns(self.variant)])[:, 1]

    def predict(self, obs: Observation, history: History, queries: np.ndarray) -> np.ndarray:
        """Success probability of top-down suction grasps at ``queries (m, 2)``, ``(m,)``."""
        m = len(queries)
        return self.predict_rows(obs, HistoryBatch.from_histories([history]),
                                 np.zeros(m, dtype=int), queries, np.arange(m))

    def save(self, directory: Path) -> list[Path]:
        """Write ``model.skops`` and ``model.json`` into ``directory``; returns both paths."""
        directory.mkdir(parents=True, exist_ok=True)
        sio.dump(self.booster, directory / MODEL_FILE)
        meta = {
            "format": FORMAT,
            "variant": self.variant,
            "feature_names": self.feature_names,
            "prior": self.prior.to_dict(),
            "booster_params": self.booster.get_params(),
            "sklearn_version": sklearn.__version__,
        }
        (directory / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return [directory / MODEL_FILE, directory / META_FILE]

    @classmethod
    def load(cls, directory: Path) -> AffordanceModel:
        """Read a model written by :meth:`save`; refuses unknown formats and untrusted types."""
        try:
            meta = json.loads((directory / META_FILE).read_text())
            untrusted = sio.get_untrusted_types(file=directory / MODEL_FILE)
        except (OSError, ValueError) as exc:
            raise StoreError(f"affordance model in {directory} is unreadable: {exc}") from exc
        if meta.get("format") != FORMAT or meta.get("variant") not in VARIANTS:
            raise StoreError(f"{directory / META_FILE}: not a {FORMAT} model")
        unexpected = sorted(set(untrusted) - set(TRUSTED_TYPES))
        if unexpected:
            raise StoreError(f"{directory / MODEL_FILE}: refuses to load types {unexpected}")
        booster = sio.load(directory / MODEL_FILE, trusted=list(untrusted))
        model = cls(meta["variant"], booster, PhysicsPrior(**meta["prior"]))
        if model.feature_names != meta["feature_names"]:
            raise StoreError(f"{directory / META_FILE}: features differ from this version's")
        return model
