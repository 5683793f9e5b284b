"""What the collaborative planner serves from: the store's models, grasps and fitted calibrations.

Loaded once per worker (``Resources.model("fusion", load_fusion_model)``) from the store and
its ``fusion`` stage (:mod:`models_store.build.fusion`): the recognition and cluster calibration
curves, the representations' confidences, eq. 4's error model and the ``score`` model
(:mod:`workers.fusion.score`). The template classifier, the prototype
dictionary and the affordance model are loaded on first use, from their own stages.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from models_store.errors import StoreError
from models_store.labels import LabelParams
from models_store.store import Store
from workers.affordance.artifacts import load_affordance_model
from workers.classify.service import load_classifier
from workers.fusion.calibration import BinnedLogistic
from workers.fusion.database import ModelGrasps, load_grasps
from workers.fusion.recognition import ModelEntry, load_models
from workers.fusion.robustness import mode_delta
from workers.fusion.score import ScoreModel, load_score_model
from workers.prototypes.artifacts import load_prototype_model
from workers.shared.gripper import Gripper

STAGE = "fusion"
CALIBRATION_FILE = "calibration.json"
RESTING_FILE = "resting_poses.npz"
SCORE_FILE = "score.skops"
#: Recognition hypotheses kept ([Brook11]'s "n model detection results").
N_HYPOTHESES = 5


@dataclass
class FusionModel:
    """The loaded planner state.

    Attributes
    ----------
    store : Store
    gripper : Gripper
    clearance : float, metres — the labeller's table clearance (the table plane respected)
    standoffs : (s,) float, metres
    models : list of ModelEntry — every store model, for recognition
    recognition_calibration, cluster_calibration, prototype_calibration : BinnedLogistic
        P(correct | recognition score), P(success | cluster raw score), P(success | fit score)
    confidences : dict — ``{"classify": c, "prototypes": c, "history": {k: c}}`` from the stage
    score_model : ScoreModel or None — eq. 1's terms → the served ``score`` (None while the stage fits it)
    robustness : str — eq. 4's error model (:data:`workers.fusion.robustness.MODES`) the stage chose
    sigma_translation : float, metres — the labeller's σ, the ``labeller`` error model's scale
    n_hypotheses : int
    """

    store: Store
    gripper: Gripper
    clearance: float
    standoffs: np.ndarray
    models: list[ModelEntry]
    recognition_calibration: BinnedLogistic
    cluster_calibration: BinnedLogistic
    prototype_calibration: BinnedLogistic
    confidences: dict
    score_model: ScoreModel | None
    robustness: str = "paper"
    sigma_translation: float = LabelParams.sigma_translation
    n_hypotheses: int = N_HYPOTHESES
    _grasps: dict = field(default_factory=dict, repr=False)
    _classifier: object = field(default=None, repr=False)
    _affordance: object = field(default=None, repr=False)
    _prototypes: object = field(default=None, repr=False)

    @property
    def delta(self) -> float:
        """The eq. 4 perturbation size of ``robustness``, metres (0: eq. 4 not applied)."""
        return mode_delta(self.robustness, self.sigma_translation)

    @property
    def object_ids(self) -> list[str]:
        return [m.object_id for m in self.models]

    def grasps(self, object_id: str) -> ModelGrasps:
        """The store grasps of one model (loaded once)."""
        if object_id not in self._grasps:
            self._grasps[object_id] = load_grasps(self.store, object_id)
        return self._grasps[object_id]

    def classifier(self):
        """The served template classifier ([Bohg16]), loaded on first use."""
        if self._classifier is None:

            self._classifier = load_classifier(self.store)
        return self._classifier

    def prototypes(self):
        """The served prototype dictionary ([Detry13]), loaded on first use."""
        if self._prototypes is None:

            self._prototypes = load_prototype_model(self.store)
        return self._prototypes

    def affordance(self):
        """The served exploration-history model ([Veres20]), loaded on first use."""
        if self._affordance is None:

            self._affordance = load_affordance_model(self.store.path)
        return self._affordance

    def history_confidence(self, k: int) -> float:
        """C(history|o) for ``k`` attempts: the stage's value at the nearest measured length."""
        table = {int(n): float(c) for n, c in self.confidences["history"].items()}
        return table[min(table, key=lambda n: (abs(n - k), -n))]


def load_fusion_model(store: Store) -> FusionModel:
    """The planner of ``store`` (its ``fusion`` stage must exist), every model's grasps and
    regressors built: a plan then pays for none of them (the cost, measured:
    docs/methods/fusion.md § What the planner serves from)."""
    if STAGE not in store.manifest.get("models", {}):
        raise StoreError(f"{store.path}: no fusion calibration (rebuild the store with `graspdb store build`)")
    doc = json.loads((store.path / STAGE / CALIBRATION_FILE).read_text())
    if "score" not in doc:
        raise StoreError(f"{store.path}: its fusion stage predates the calibrated score (rebuild the store with "
                         "`graspdb store build`)")
    model = fusion_model(store, doc, load_score_model(store.path / STAGE / SCORE_FILE, doc["score"]["kind"]))
    for object_id in model.object_ids:
        grasps = model.grasps(object_id)
        for pose_index in (*np.unique(grasps.pose_index).tolist(), -1):  # -1: a pose the store did not render
            grasps.regressor(int(pose_index))
    return model


def fusion_model(store: Store, doc: dict, score_model: ScoreModel | None) -> FusionModel:
    """The planner from the stage's ``calibration.json`` document ``doc`` (the stage itself plans
    with ``score_model`` None while it fits it; eq. 4's mode ``doc["robustness"]``, default the paper's)."""
    params = LabelParams.from_dict(store.manifest["labeller"])
    return FusionModel(
        store=store,
        gripper=Gripper.from_dict(store.manifest["gripper"]),
        clearance=float(params.table_clearance),
        standoffs=np.asarray(store.manifest["standoffs"], dtype=np.float64),
        models=load_models(store, load_resting(store)),
        recognition_calibration=BinnedLogistic.from_dict(doc["recognition"]),
        cluster_calibration=BinnedLogistic.from_dict(doc["cluster"]),
        prototype_calibration=BinnedLogistic.from_dict(doc["prototypes"]),
        confidences=doc["confidences"],
        score_model=score_model,
        robustness=doc.get("robustness", "paper"),
        sigma_translation=float(params.sigma_translation),
    )


def load_resting(store: Store) -> dict[str, np.ndarray]:
    """The stage's resting poses ``{object id: (k, 4, 4)}``."""
    with np.load(store.path / STAGE / RESTING_FILE, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
