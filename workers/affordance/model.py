"""The history-conditioned suction affordance model and its three [Veres20] §IV-C variants.

p(success at query point | object points, history) for a suction cup, per object point (table
frame, metres): a scikit-learn HistGradientBoostingClassifier with binary cross-entropy
([Veres20] eq. 1) on the rows of :mod:`workers.affordance.features` — the guided network's
encoders replaced by explicit descriptors, its fusion and decoder by the booster's trees. One
model serves every history length k (k = 0 is the learned shape prior). Variants: ``baseline``
(query features only), ``image`` (plus the support pooling), ``force_torque`` (plus the physics;
the one served). Saved without pickle: ``model.skops`` (trusted types) + ``model.json``; the
booster runs on one OpenMP thread. The mapping to [Veres20] and why: docs/methods/affordance.md
§ The model.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sklearn
import skops.io as sio
from sklearn.ensemble import HistGradientBoostingClassifier

from models_store.errors import StoreError
from models_store.skops_file import load_trusted
from workers.affordance.com import ComEstimate, PhysicsPrior
from workers.affordance.features import GROUPS, Observation, feature_matrix
from workers.affordance.history import HistoryBatch, OneHistoryPredictor
from workers.shared.threads import one_thread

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


def n_columns(variant: str) -> int:
    """Width of a variant's feature matrix (its groups lead the full matrix, in order)."""
    return sum(len(GROUPS[g]) for g in VARIANTS[variant])


def fit_booster(X: np.ndarray, y: np.ndarray, seed: int,
                params: dict | None = None) -> HistGradientBoostingClassifier:
    """Fit the gradient-boosted classifier on feature rows ``X (r, f)`` and outcomes ``y (r,)``."""
    booster = HistGradientBoostingClassifier(
        loss="log_loss", random_state=seed, **(params or BOOSTER_PARAMS))
    with one_thread("openmp"):  # docs/methods/affordance.md § The model
        return booster.fit(X, y)


@dataclass
class AffordanceModel(OneHistoryPredictor):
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
        with one_thread("openmp"):  # docs/methods/affordance.md § The model
            return self.booster.predict_proba(X[:, : n_columns(self.variant)])[:, 1]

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
        except (OSError, ValueError) as exc:
            raise StoreError(f"affordance model in {directory} is unreadable: {exc}") from exc
        if meta.get("format") != FORMAT or meta.get("variant") not in VARIANTS:
            raise StoreError(f"{directory / META_FILE}: not a {FORMAT} model")
        booster = load_trusted(directory / MODEL_FILE, TRUSTED_TYPES, HistGradientBoostingClassifier)
        model = cls(meta["variant"], booster, PhysicsPrior(**meta["prior"]))
        if model.feature_names != meta["feature_names"]:
            raise StoreError(f"{directory / META_FILE}: features differ from this version's")
        return model
