"""Template classification of a scene: ranked grasps with their success probability ([Bohg16] §III, §IV).

For an observed cloud and its viewpoint: candidates (:mod:`workers.classify.candidates`) on the
segmented objects or the client's own hand poses; one base template per origin
(:mod:`workers.classify.templates`); probe features Φ (eq. 5–7); ``y = p(l(Φ_g) = 1 | g, O)``
(eq. 2) from the forest of the grasp's stand-off (eq. 8); grasps ranked by ``y`` (eq. 3).

Every returned grasp is what a robot executes, in the cloud's frame, metres: ``pose`` (hand frame
at closing, where :func:`workers.shared.execution.guarded_stop` stops above the RANSAC table plane),
``pregrasp``, ``width`` (the full aperture) and ``score``, the calibrated success probability (the
raw vote share stays as ``forest_probability``). Why: docs/methods/classify.md § The served answer.

:func:`classify_cloud` is the one function behind ``graspdb classify``, the ``classify``
worker task and ``POST /v1/grasps/classify``.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from sklearn.ensemble import RandomForestClassifier

from graspdb.defaults import DEFAULT_CANDIDATES, DEFAULT_TOP_K
from models_store.errors import InputError, StoreError
from models_store.exemplars import ExemplarTable, exemplar_table
from models_store.store import Store
from workers.classify.artifacts import STAGE, forest_file, leaf_dir, load_calibration
from workers.classify.calibration import Calibration
from workers.classify.candidates import (
    ClientTemplates,
    client_templates,
    link_templates,
    sample_origins,
    sampled_candidates,
)
from workers.classify.forest import load_forest, positive_probability
from workers.classify.leaf_index import LeafIndex, load_leaf_index
from workers.classify.probes import probe_features
from workers.classify.templates import TemplateSpec, extract_templates
from workers.shared.execution import guarded_stop
from workers.shared.geometry import pose_to_matrix
from workers.shared.grasp import AnswerGrasp
from workers.shared.gripper import Gripper
from workers.shared.normals import estimate_normals
from workers.shared.observation import SceneObservation
from workers.shared.visibility import Visibility

#: The normal-fit radius of :func:`workers.shared.normals.estimate_normals`, which the store build uses.
NORMAL_RADIUS = inspect.signature(estimate_normals).parameters["radius"].default
#: Relative deviation from 1 of a client quaternion's norm that is renormalised, not refused.
QUATERNION_TOLERANCE = 0.01


@dataclass
class TemplateClassifier:
    """What classification and retrieval serve from, loaded from a store's ``forests`` stage.

    Attributes
    ----------
    store : Store
    forests : list of RandomForestClassifier
        One per stand-off.
    calibrations : list of Calibration
        Vote share -> success probability of each forest.
    leaves : list of LeafIndex
        The leaf → exemplar index of each forest.
    exemplars : ExemplarTable
        The store's exemplar records (object, category, set, view, grasps, labels).
    standoffs : (s,) float, metres
    n_rolls : int
    pairs : (n, 2, 2) float
        Probe pairs of the manifest.
    spec : TemplateSpec
    gripper : Gripper
    table_clearance : float, metres
        Where the guarded approach stops above the table (the store's labeller parameter).
    origin_voxel : float, metres
        Voxel of the stratified template-origin sampling (as the build sampled them).
    """

    store: Store
    forests: list[RandomForestClassifier]
    calibrations: list[Calibration]
    leaves: list[LeafIndex]
    exemplars: ExemplarTable
    standoffs: np.ndarray
    n_rolls: int
    pairs: np.ndarray
    spec: TemplateSpec
    gripper: Gripper
    table_clearance: float
    origin_voxel: float
    _meshes: dict = field(default_factory=dict, repr=False)

    def mesh(self, object_index: int):
        """The trimesh of object ``object_index`` (manifest order), object frame; loaded once."""
        if object_index not in self._meshes:
            self._meshes[object_index] = self.store.load_mesh(str(self.exemplars.object_ids[object_index]))
        return self._meshes[object_index]


def assemble_classifier(store: Store, forests: list[RandomForestClassifier], leaves: list[LeafIndex],
                        calibrations: list[Calibration] | None = None) -> TemplateClassifier:
    """A classifier from per-stand-off forests, leaf indexes and calibrations, with the store's exemplars and parameters.

    The evaluations use it with forests fitted on a train split (and their own calibrations, or
    none: ``score`` is then the vote share); :func:`load_classifier` with the store's served ones.
    """
    manifest = store.manifest
    identity = Calibration(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    return TemplateClassifier(
        store=store,
        forests=list(forests),
        calibrations=list(calibrations) if calibrations is not None else [identity] * len(forests),
        leaves=list(leaves),
        exemplars=exemplar_table(store),
        standoffs=np.asarray(manifest["standoffs"], dtype=np.float64),
        n_rolls=int(manifest["n_rolls"]),
        pairs=np.asarray(manifest["probe_pairs"], dtype=np.float64),
        spec=TemplateSpec(**manifest["template"]),
        gripper=Gripper.from_dict(manifest["gripper"]),
        table_clearance=float(manifest["table_clearance"]),
        origin_voxel=float(manifest["origin_voxel"]),
    )


def load_classifier(store: Store) -> TemplateClassifier:
    """The served classifier of ``store`` (its ``forests`` stage).

    Raises
    ------
    StoreError
        The store was built without the ``forests`` stage.
    """
    if STAGE not in store.manifest.get("models", {}):
        raise StoreError(f"{store.path}: no template classifier (rebuild the store with `graspdb store build`)")
    n_standoffs = len(store.manifest["standoffs"])
    return assemble_classifier(store, [load_forest(forest_file(store.path, s)) for s in range(n_standoffs)],
                               [load_leaf_index(leaf_dir(store.path, s)) for s in range(n_standoffs)],
                               [load_calibration(store.path, s) for s in range(n_standoffs)])


@dataclass(frozen=True)
class ScoredGrasps:
    """Every candidate grasp of a scene with its probability (unranked).

    Attributes
    ----------
    poses : (m, 4, 4) float
        Hand frames at closing (sampled ones: where the guarded approach stops), the cloud's frame.
    standoff : (m,) int
        Stand-off index (which forest scored it).
    roll : (m,) int
        Roll index of a sampled candidate; −1 for a client pose (its roll is its own).
    depth : (m,) float, metres
        TCP depth behind the template origin.
    features : (q, 3n) float32
        Probe features of the distinct (template, roll) pairs.
    feature_row : (m,) int
        Row of ``features`` of each grasp.
    forest_probability : (m,) float
        ``p(l = 1 | g, O)`` ([Bohg16] eq. 2), the vote share.
    probability : (m,) float
        Its calibrated success probability.
    """

    poses: np.ndarray
    standoff: np.ndarray
    roll: np.ndarray
    depth: np.ndarray
    features: np.ndarray
    feature_row: np.ndarray
    forest_probability: np.ndarray
    probability: np.ndarray

    def ranked(self) -> np.ndarray:
        """Grasp indices by calibrated probability, best first ([Bohg16] eq. 3).

        Ties — the isotonic map is flat over ranges of votes — go to the higher vote share,
        then to candidate order.
        """
        return np.lexsort((np.arange(len(self.probability)), -self.forest_probability, -self.probability))


def pose_matrices(grasps: list[dict]) -> np.ndarray:
    """Client poses ``[{"position": [x, y, z], "orientation": [x, y, z, w]}, …]`` as ``(k, 4, 4)``.

    Raises
    ------
    InputError
        ``grasps``: empty; ``grasps.{i}.orientation``: not a unit quaternion.
    """
    if not len(grasps):
        raise InputError("grasps", "empty: give at least one pose, or leave grasps out to sample candidates")
    q = np.asarray([g["orientation"] for g in grasps], dtype=np.float64).reshape(-1, 4)
    position = np.asarray([g["position"] for g in grasps], dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(position).all() and np.isfinite(q).all()):
        raise InputError("grasps", "poses must be finite numbers")
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if len(bad):
        raise InputError(f"grasps.{bad[0]}.orientation", f"not a unit quaternion [x, y, z, w] (norm {norm[bad[0]]:.4g})")
    return pose_to_matrix(position, q / norm[:, None])


def template_reach(spec: TemplateSpec) -> float:
    """Farthest a template's cells and lines reach from its origin, metres: ``hypot(D/2, h)``."""
    return float(np.hypot(spec.diameter / 2.0, spec.height))


def within_box(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(k,)`` int, ascending: the indices of ``points (n, 3)`` inside the box ``[lo, hi]``."""
    return np.flatnonzero(((points >= lo) & (points <= hi)).all(axis=1))


def scene_templates(points: np.ndarray, origins: np.ndarray, frames: np.ndarray, visibility: Visibility,
                    spec: TemplateSpec) -> np.ndarray:
    """Base templates ``(g, 3, cells, cells)`` of many origins, one batched extraction.

    Only the points within :func:`template_reach` of the origins' box are read (the surface
    channel sees no others). Rounded through float16, the precision the store keeps its
    training templates in, so a scene's features are computed from exactly what the forests
    were trained on.
    """
    reach = template_reach(spec)
    near = points[within_box(points, origins.min(axis=0) - reach, origins.max(axis=0) + reach)]
    return extract_templates(near, origins, frames, visibility, spec).astype(np.float16).astype(np.float32)


def normals_at(points: np.ndarray, index: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """Outward normals ``(g, 3)`` at ``points[index]``, equal to :func:`workers.shared.normals.estimate_normals` over the cloud.

    The fit at a point uses only neighbours within ``NORMAL_RADIUS``, so fitting on the points
    that near an origin gives the whole cloud's normals at the origins at a fraction of the cost.
    The neighbours are searched among the points of the origins' bounding box grown by the
    radius (a k-d tree of the whole cloud cost more than the rest of this).
    """
    origins = points[index]
    crop = within_box(points, origins.min(axis=0) - NORMAL_RADIUS, origins.max(axis=0) + NORMAL_RADIUS)
    found = cKDTree(points[crop]).query_ball_point(origins, NORMAL_RADIUS)
    near = crop[np.unique(np.concatenate([np.asarray(nb, dtype=np.int64) for nb in found]))]
    normals = estimate_normals(points[near], viewpoint)
    return normals[np.searchsorted(near, index)]


def score_sampled(model: TemplateClassifier, obs: SceneObservation, max_candidates: int) -> ScoredGrasps:
    """Sample candidates on the segmented scene and score all ``g × n_rolls × s`` grasps.

    Per-point work past the segmentation is bounded by the candidates: normals and templates
    read the points within reach of the origins, the visibility model those seen through there.
    """
    points, viewpoint, scene = obs.points, obs.viewpoint, obs.segmentation()
    index = sample_origins(scene, points, max_candidates, model.origin_voxel, np.random.default_rng([obs.seed, 1]))
    reach = template_reach(model.spec)
    near = within_box(points, points[index].min(axis=0) - reach, points[index].max(axis=0) + reach)
    local = points[near]
    cand = sampled_candidates(index, points[index], normals_at(local, np.searchsorted(near, index), viewpoint),
                              scene.table.normal, model.standoffs, model.n_rolls)
    templates = scene_templates(local, cand.origins, cand.frames, obs.visibility(cand.origins, reach), model.spec)
    g, r, s = len(cand.origins), model.n_rolls, len(model.standoffs)
    features = probe_features(templates, model.pairs, r).reshape(g * r, -1)
    votes = np.stack([positive_probability(f, features) for f in model.forests], axis=1).reshape(-1)  # (g·r·s,)
    grid = np.indices((g, r, s)).reshape(3, -1)
    stop = guarded_stop(cand.poses.reshape(-1, 4, 4), model.standoffs[grid[2]], model.gripper, scene.table.normal,
                        scene.table.offset, model.table_clearance)
    keep = np.flatnonzero(stop.reachable)
    calibrated = np.empty_like(votes)
    for k, calibration in enumerate(model.calibrations):
        mine = grid[2] == k
        calibrated[mine] = calibration(votes[mine])
    return ScoredGrasps(
        poses=stop.poses[keep],
        standoff=grid[2][keep],
        roll=grid[1][keep],
        depth=stop.depth[keep],
        features=features,
        feature_row=(grid[0] * r + grid[1])[keep],
        forest_probability=votes[keep],
        probability=calibrated[keep],
    )


def score_client(model: TemplateClassifier, obs: SceneObservation, grasps: list[dict]) -> ScoredGrasps:
    """Score client hand poses, each by the forest of its nearest stand-off."""
    poses = pose_matrices(grasps)
    linked = client_templates(obs.points, poses, model.standoffs, reach=model.spec.height,
                              axis_radius=2 * model.spec.cell_size)
    return score_linked(model, obs, poses, linked)


def score_linked(model: TemplateClassifier, obs: SceneObservation, poses: np.ndarray,
                 linked: ClientTemplates) -> ScoredGrasps:
    """Score hand poses ``(k, 4, 4)`` (the cloud's frame) whose templates ``linked`` every one has."""
    templates = scene_templates(obs.points, linked.origins, linked.frames,
                                obs.visibility(linked.origins, template_reach(model.spec)), model.spec)
    features = probe_features(templates, model.pairs, 1)[:, 0]
    votes, calibrated = np.empty(len(poses)), np.empty(len(poses))
    for s, (forest, calibration) in enumerate(zip(model.forests, model.calibrations)):
        mine = linked.standoff == s
        if mine.any():
            votes[mine] = positive_probability(forest, features[mine])
            calibrated[mine] = calibration(votes[mine])
    return ScoredGrasps(poses=poses, standoff=linked.standoff, roll=np.full(len(poses), -1), depth=linked.depth,
                        features=features, feature_row=np.arange(len(poses)), forest_probability=votes,
                        probability=calibrated)


def score_poses(model: TemplateClassifier, obs: SceneObservation, poses: np.ndarray) -> np.ndarray:
    """The calibrated success probability ``(k,)`` of any hand poses ``(k, 4, 4)`` (cloud frame) by
    the forests, NaN where a pose has no template on the observed surface (the classifier cannot
    speak of it: :func:`workers.classify.candidates.link_templates`)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    linked, problems = link_templates(obs.points, poses, model.standoffs, reach=model.spec.height,
                                      axis_radius=2 * model.spec.cell_size, tree=obs.tree())
    ok = np.array([p is None for p in problems], dtype=bool)
    out = np.full(len(poses), np.nan)
    if ok.any():
        part = ClientTemplates(linked.origins[ok], linked.frames[ok], linked.depth[ok], linked.standoff[ok])
        out[ok] = score_linked(model, obs, poses[ok], part).probability
    return out


def score_scene(model: TemplateClassifier, obs: SceneObservation, *, grasps: list[dict] | None = None,
                max_candidates: int = DEFAULT_CANDIDATES) -> ScoredGrasps:
    """All candidate grasps of a scene, scored (sampled ones, or the client's ``grasps``).

    Parameters
    ----------
    model : TemplateClassifier
    obs : SceneObservation
        The checked cloud (objects and table, any frame, metres) and its viewpoint; its
        segmentation and visibility model are made on first use and shared with whatever else
        reads the same observation (the planner's representations). ``obs.seed`` seeds the
        RANSAC hypotheses and the origin sampling.
    grasps : list of {"position", "orientation"}, optional
        Client hand poses at closing to score instead of sampling.
    max_candidates : int
        Template origins sampled on the objects (each gives ``n_rolls × s`` grasps).

    Raises
    ------
    InputError
        Naming the field (see :mod:`workers.shared.scene` and :mod:`workers.classify.candidates`).
    """
    if grasps is not None:
        return score_client(model, obs, grasps)
    if int(max_candidates) < 1:
        raise InputError("max_candidates", f"must be at least 1, got {max_candidates}")
    return score_sampled(model, obs, int(max_candidates))


def grasp_doc(model: TemplateClassifier, scored: ScoredGrasps, i: int) -> dict:
    """The wire form of grasp ``i``: pose, pre-grasp, width, score (calibrated), forest probability, depth, stand-off, roll."""
    return AnswerGrasp(scored.poses[i], scored.depth[i], scored.probability[i], {
        "forest_probability": float(scored.forest_probability[i]),
        "depth": float(scored.depth[i]),
        "standoff": int(scored.standoff[i]),
        "roll": None if scored.roll[i] < 0 else int(scored.roll[i]),
    }).doc(model.gripper)


def classify_cloud(model: TemplateClassifier, points: np.ndarray, viewpoint: np.ndarray, *, top_k: int = DEFAULT_TOP_K,
                   max_candidates: int = DEFAULT_CANDIDATES, grasps: list[dict] | None = None, seed: int = 0,
                   frame_id: str = "") -> dict:
    """The ``top_k`` best grasps of a scene ([Bohg16] eq. 3), as ``graspdb classify --json`` prints them.

    Parameters are those of :func:`score_scene`, plus ``top_k`` (grasps returned) and
    ``frame_id`` (echoed).

    Returns
    -------
    dict
        ``{"grasps": [{"pose", "pregrasp", "width", "score", "forest_probability", "depth", "standoff",
        "roll"}, …], "frame_id"}``,
        best first; positions in metres in the cloud's frame.
    """
    if int(top_k) < 1:
        raise InputError("top_k", f"must be at least 1, got {top_k}")
    scored = score_scene(model, SceneObservation.checked(points, viewpoint, seed), grasps=grasps,
                         max_candidates=max_candidates)
    return {"grasps": [grasp_doc(model, scored, i) for i in scored.ranked()[: int(top_k)]], "frame_id": frame_id}
