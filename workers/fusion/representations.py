"""The representations a plan can fuse, and how each is built from one observation.

:data:`BUILDERS` maps a request's representation name to ``builder(model, inputs) ->
list[Representation]``: a new one is a builder here and its name in
:data:`workers.fusion.names.REPRESENTATIONS`. All in the table frame, metres ([Brook11] eq. 2–6):

* ``cluster`` — bounding-box grasps, the calibrated heuristic; confidence eq. 5;
* ``recognition`` — one per top ``n_hypotheses`` registration: the model's store grasps, the
  regression over them (eq. 2–3); confidence eq. 6;
* ``classify`` ([Bohg16]) — its best grasps; any grasp scored by its forests, abstaining where
  the grasp meets no observed surface; ``prototypes`` ([Detry13]) — its fitted parts' grasps; any
  grasp by the regression over them, abstaining far from every one; confidence = a Brier skill;
* ``history`` ([Veres20]) — proposes nothing; the affordance at each grasp's TCP; confidence =
  a Brier skill per history length. Simplification, named: a suction map judges a parallel-jaw
  grasp. Every evaluation goes through eq. 4 with the store's chosen error model
  (``model.delta``). Each choice: docs/methods/fusion.md § Representations.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from models_store.errors import InputError
from workers.affordance.features import OBSERVATION_PITCH, resample_surface
from workers.affordance.features import Observation as TopSurface
from workers.classify.service import score_poses, score_scene, template_reach
from workers.fusion.cluster_planner import bounding_box, propose, raw_scores, score_points
from workers.fusion.fusion import Candidates, Representation
from workers.fusion.hypotheses import confidences
from workers.fusion.names import REPRESENTATIONS
from workers.fusion.observation import Observation
from workers.fusion.recognition import Match, recognise
from workers.fusion.regression import GraspRegressor
from workers.fusion.robustness import robust
from workers.prototypes.fit import FitParams, prepare_snapshot, reachability
from workers.prototypes.service import fit_all
from workers.shared.execution import guarded_stop
from workers.shared.geometry import invert
from workers.shared.observation import SceneObservation

#: Good store grasps a recognition hypothesis proposes (best first, quality above PROPOSE_QUALITY).
PROPOSE_PER_HYPOTHESIS = 24
PROPOSE_QUALITY = 0.5
#: Grasps the template classifier proposes, and template origins it samples: 32 and 32 rather
#: than 16 and 24, the least out-of-fold log-loss of the score model on the small store's
#: validation plans (0.336 against 0.340; docs/methods/fusion.md § The score).
PROPOSE_CLASSIFY = 32
CLASSIFY_CANDIDATES = 32


def executed(model, candidates: Candidates) -> Candidates:
    """Where each proposal's guarded approach stops above the table (:mod:`workers.shared.execution`).

    The observation's table is z = 0 of its frame; proposals whose stop leaves the surface
    outside the finger pads are dropped, the rest are served (and judged) at the stop, so a
    returned pose is the pose its score is for, as the store's labels are.
    """
    if not len(candidates.poses):
        return candidates
    stop = guarded_stop(candidates.poses, candidates.depth, model.gripper, np.array([0.0, 0.0, 1.0]), 0.0,
                        model.clearance)
    keep = np.flatnonzero(stop.reachable)
    return Candidates(stop.poses[keep], stop.depth[keep], [candidates.sources[i] for i in keep])


@dataclass
class PlanInputs:
    """What the builders share for one plan.

    Attributes
    ----------
    obs : Observation
    names : list of str — the requested representations
    exclude : set of str — store object ids left out of recognition and regression
    history : workers.affordance.history.History or None
    seed : int
    """

    obs: Observation
    names: list
    exclude: set
    history: object = None
    seed: int = 0
    _matches: list | None = field(default=None, repr=False)
    _scene: SceneObservation | None = field(default=None, repr=False)

    def matches(self, model) -> list[Match]:
        """The registrations of the cluster against the non-excluded models (computed once)."""
        if self._matches is None:
            models = [m for m in model.models if m.object_id not in self.exclude]
            self._matches = recognise(self.obs.cluster, models, seed=self.seed)
        return self._matches

    def scene(self) -> SceneObservation:
        """The one observation the classifier and the prototype fit share: the object at full
        resolution (:meth:`workers.fusion.observation.Observation.scene`), made once."""
        if self._scene is None:
            self._scene = self.obs.scene(self.seed)
        return self._scene

    def hypotheses(self, model) -> tuple[list[Match], np.ndarray]:
        """The top ``n_hypotheses`` matches and their calibrated P(correct)."""
        top = self.matches(model)[: model.n_hypotheses]
        return top, model.recognition_calibration.predict(np.array([m.score for m in top]))


@dataclass
class ClusterRepresentation:
    name: str
    key: str
    confidence: float
    obs: Observation
    model: object

    def propose(self) -> Candidates:
        poses, depth = propose(self.obs.cluster, self.model.gripper, self.model.clearance)
        return executed(self.model, Candidates(poses, depth, [{} for _ in range(len(poses))]))

    def evaluate(self, poses: np.ndarray) -> np.ndarray:
        points, box = score_points(self.obs.cluster), bounding_box(self.obs.cluster)
        calibration = self.model.cluster_calibration

        def explicit(p: np.ndarray) -> np.ndarray:
            raw = raw_scores(p, points, box, self.model.gripper, self.model.clearance)
            return np.where(raw > 0, calibration.predict(raw), 0.0)

        return robust(explicit, poses, self.model.delta)


@dataclass
class RecognitionRepresentation:
    name: str
    key: str
    confidence: float
    match: Match
    probability: float
    model: object

    def propose(self) -> Candidates:
        grasps = self.model.grasps(self.match.object_id)
        rows = grasps.rows(self.match.pose_index)
        rows = rows[grasps.quality[rows] > PROPOSE_QUALITY]
        rows = rows[np.argsort(-grasps.quality[rows], kind="stable")[:PROPOSE_PER_HYPOTHESIS]]
        return executed(self.model, Candidates(self.match.T_table_object @ grasps.poses[rows], grasps.depth[rows],
                                               [{"object_id": self.match.object_id, "grasp": int(i)} for i in rows]))

    def evaluate(self, poses: np.ndarray) -> np.ndarray:
        regressor = self.model.grasps(self.match.object_id).regressor(self.match.pose_index)
        to_object = invert(self.match.T_table_object)
        return robust(lambda p: regressor.predict(to_object @ p), poses, self.model.delta)


def best_first(probability: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` highest ``probability`` values, best first (ties: the given order)."""
    return np.lexsort((np.arange(len(probability)), -probability))[:n]


@dataclass
class ScoredSet:
    """A method that samples and scores its own grasps: proposes the ``n_propose`` best.

    Attributes
    ----------
    poses : (m, 4, 4) float, table frame — its grasps at the guarded stop
    probability : (m,) float — their calibrated success probability
    depth : (m,) float, metres
    sources : list of dict, (m,) — the store ids each came from
    n_propose : int
    model : FusionModel
    """

    name: str
    key: str
    confidence: float
    poses: np.ndarray
    probability: np.ndarray
    depth: np.ndarray
    sources: list
    n_propose: int
    model: object

    def propose(self) -> Candidates:
        best = best_first(self.probability, self.n_propose)
        return Candidates(self.poses[best], self.depth[best], [self.sources[i] for i in best])


@dataclass(kw_only=True)
class ClassifyRepresentation(ScoredSet):
    """The template classifier ([Bohg16]) on the plan's ``scene`` (its frame ``T_cloud_table``
    from the table frame): scores any grasp by its forests (NaN where it has no template)."""

    scene: SceneObservation
    T_cloud_table: np.ndarray
    #: The last pool it scored and its scores: the fusion stage fuses one pool once per eq. 4 mode.
    _last: tuple | None = field(default=None, repr=False, compare=False)

    def evaluate(self, poses: np.ndarray) -> np.ndarray:
        """Explicitly at ``poses`` by the forests (its own proposals keep their sampled score); at
        eq. 4's perturbations by the regression of eq. 2–3 over every grasp it scored explicitly
        ([Brook11] §IV-D: "either explicitly or by using the regression method"; a template a
        perturbation would cost 7× the plan's classification)."""
        nominal = self.explicit(poses)
        known = np.isfinite(nominal)
        regressor = GraspRegressor(np.concatenate([self.poses, poses[known]]),
                                   np.concatenate([self.probability, nominal[known]]))
        return robust(regressor.predict, poses, self.model.delta, nominal=nominal)

    def explicit(self, poses: np.ndarray) -> np.ndarray:
        """The forests' calibrated probability at table-frame ``poses (m, 4, 4)`` (NaN: no template);
        a pose it sampled itself keeps the score it was sampled with (the last pool's, once)."""
        if self._last is not None and self._last[0].shape == poses.shape and np.array_equal(self._last[0], poses):
            return self._last[1].copy()
        out = np.full(len(poses), np.nan)
        if not len(poses):
            return out
        own = cKDTree(self.poses.reshape(-1, 16)).query(poses.reshape(-1, 16), distance_upper_bound=1e-9)[1]
        mine = own < len(self.poses)
        out[mine] = self.probability[own[mine]]
        if (~mine).any():
            out[~mine] = score_poses(self.model.classifier(), self.scene, self.T_cloud_table @ poses[~mine])
        self._last = (poses.copy(), out.copy())
        return out


@dataclass
class PrototypeRepresentation(ScoredSet):
    """The prototype fit ([Detry13]): its fitted parts' grasps; scores any grasp by the regression
    of eq. 2–3 over them (abstaining far from every one)."""

    def evaluate(self, poses: np.ndarray) -> np.ndarray:
        return robust(GraspRegressor(self.poses, self.probability).predict, poses, self.model.delta)


@dataclass
class HistoryRepresentation:
    name: str
    key: str
    confidence: float
    affordance: object
    obs: Observation
    history: object

    def propose(self) -> Candidates:
        return Candidates.empty()

    def evaluate(self, poses: np.ndarray) -> np.ndarray:

        top = TopSurface(resample_surface(self.obs.cluster, OBSERVATION_PITCH))
        return self.affordance.predict(top, self.history, poses[:, :2, 3])


def build_cluster(model, inputs: PlanInputs) -> list[Representation]:
    if "recognition" in inputs.names:
        _, probability = inputs.hypotheses(model)
        c_cluster, _ = confidences(probability)
    else:
        c_cluster = 1.0
    return [ClusterRepresentation("cluster", "cluster", c_cluster, inputs.obs, model)]


def build_recognition(model, inputs: PlanInputs) -> list[Representation]:
    top, probability = inputs.hypotheses(model)
    _, c = confidences(probability)
    if "cluster" not in inputs.names:  # eq. 6 without the cluster: the hypotheses share everything
        c = c / c.sum() if c.sum() > 0 else c
    return [RecognitionRepresentation("recognition", f"recognition:{m.object_id}", float(ci), m, float(p), model)
            for m, p, ci in zip(top, probability, c)]


def build_classify(model, inputs: PlanInputs) -> list[Representation]:

    classifier, scene = model.classifier(), inputs.scene()
    # one visibility window for its sampling and for the pooled grasps' templates, whose origins
    # lie within a template height of the object
    scene.visibility(scene.points[scene.segmentation().object_points],
                     template_reach(classifier.spec) + classifier.spec.height)
    scored = score_scene(classifier, scene, max_candidates=CLASSIFY_CANDIDATES)
    sources = [{"standoff": int(s), "roll": int(r)} for s, r in zip(scored.standoff, scored.roll)]
    # classify serves its poses at the guarded stop already
    return [ClassifyRepresentation("classify", "classify", model.confidences["classify"],
                                   invert(inputs.obs.T_cloud_table) @ scored.poses,
                                   np.asarray(scored.probability, dtype=np.float64), np.asarray(scored.depth),
                                   sources, PROPOSE_CLASSIFY, model, scene=scene,
                                   T_cloud_table=inputs.obs.T_cloud_table)]


def build_prototypes(model, inputs: PlanInputs) -> list[Representation]:
    fitted = prototype_fits(model.prototypes(), inputs.obs, inputs.scene())
    if fitted is None:
        return []
    poses, score, depth, ids = fitted
    return [PrototypeRepresentation("prototypes", "prototypes", model.confidences["prototypes"],
                                    poses, model.prototype_calibration.predict(score), depth,
                                    [{"prototype_id": i} for i in ids], len(ids), model)]


def prototype_fits(prototypes, obs: Observation, scene: SceneObservation):
    """Every prototype fitted to the observation ([Detry13] eq. 7), its grasps in the table frame.

    ``scene`` : :meth:`workers.fusion.observation.Observation.scene`, which a plan shares with
    the classifier and the ``fusion`` stage calibrates on (its seed seeds the fits).

    Returns
    -------
    ``(poses (m, 4, 4), fit score (m,), depth (m,), prototype ids)`` of the fits with a
    collision-free reachable pose (score > 0), or None when the snapshot has too few object
    points for a part (the prototype fit cannot speak; the other representations still plan).
    """

    params = FitParams()
    try:
        snapshot = prepare_snapshot(scene, min_points=prototypes.min_points)
    except InputError:
        return None
    fits = fit_all(prototypes, snapshot, reachability(snapshot.table, None, None), params, scene.seed)
    keep = [i for i, f in enumerate(fits) if f.score > 0]
    to_table = invert(obs.T_cloud_table)
    return (np.array([to_table @ fits[i].T_cloud_hand for i in keep]).reshape(-1, 4, 4),
            np.array([min(1.0, fits[i].score) for i in keep]), np.array([fits[i].depth for i in keep]),
            [prototypes.dictionary.ids[i] for i in keep])


def build_history(model, inputs: PlanInputs) -> list[Representation]:
    if inputs.history is None or not len(inputs.history):
        return []
    return [HistoryRepresentation("history", "history", model.history_confidence(len(inputs.history)),
                                  model.affordance(), inputs.obs, inputs.history)]


BUILDERS: dict[str, Callable[[object, PlanInputs], list[Representation]]] = {
    "cluster": build_cluster,
    "recognition": build_recognition,
    "classify": build_classify,
    "prototypes": build_prototypes,
    "history": build_history,
}
#: A representation whose skill the ``fusion`` stage measured on store data (``confidences``) is
#: below this is left out of a request that names none: after the normalisation of eq. 1 its
#: weight is negligible, its cost is not (the prototype fit on the small store: skill 0.00 out
#: of fold, about twice the rest of the plan's time, bench_fusion.md; docs/results/fusion.md's
#: ablation).
MIN_DEFAULT_SKILL = 0.05


def default_names(confidences: dict) -> list[str]:
    """The representations a request that names none fuses: every one but those of too little measured skill."""
    return [name for name in REPRESENTATIONS
            if not isinstance(confidences.get(name), float) or confidences[name] >= MIN_DEFAULT_SKILL]
