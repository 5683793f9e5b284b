"""The collaborative grasp planner behind ``POST /v1/grasps/plan`` and ``graspdb plan`` ([Brook11]).

:func:`plan_cloud` segments the cloud (:mod:`workers.fusion.observation`), builds the
requested representations (:mod:`workers.fusion.representations`), fuses them by eq. 1
(:mod:`workers.fusion.fusion`), scores every pooled grasp with the store's calibrated score model
(:mod:`workers.fusion.score`) and returns the ``top_k`` grasps by ``score``, best first, each with
eq. 1's ``confidence``, every representation's contribution and the store ids it came from, and
the recognition hypotheses with their calibrated probabilities and poses.

``score`` is a success probability a robot thresholds (fitted on validation objects);
``naive=True`` is [Brook11] §V-A's naive planner: the top recognition result's store grasps
with success probability over ``NAIVE_QUALITY`` (0.9), ``score`` = their store label. Poses in
the cloud's frame, metres. Nothing plannable: an empty list with a ``reason``. Why:
docs/methods/fusion.md § The plan.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from graspdb.defaults import DEFAULT_SEED, DEFAULT_TOP_K, MAX_PLAN_TOP_K
from models_store.errors import InputError
from workers.affordance.history import History
from workers.affordance.service import parse_history
from workers.fusion.fusion import Candidates, Fused, fuse
from workers.fusion.model import FusionModel
from workers.fusion.observation import observe
from workers.fusion.representations import BUILDERS, PlanInputs, default_names, executed
from workers.shared.geometry import invert
from workers.shared.grasp import AnswerGrasp, pose_doc

NAIVE_QUALITY = 0.9


def check_names(names, model: FusionModel, exclude) -> tuple[list[str], set[str]]:
    """Validated representation names (the model's defaults when None) and excluded object ids (InputError naming the entry)."""
    object_ids = model.object_ids
    names = default_names(model.confidences) if names is None else list(names)
    for i, name in enumerate(names):
        if name not in BUILDERS:
            raise InputError(f"representations[{i}]", f"unknown representation {name!r}; known: {', '.join(BUILDERS)}")
    if not names:
        raise InputError("representations", "empty: name at least one representation")
    known = set(object_ids)
    for i, object_id in enumerate(exclude or ()):
        if object_id not in known:
            raise InputError(f"exclude_objects[{i}]", f"unknown store object {object_id!r}")
    return names, set(exclude or ())


def table_history(history, obs):
    """The request's attempts validated on the cloud and expressed in the observation's table frame."""

    parsed = parse_history(history, obs.cloud_points)
    if not len(parsed):
        return None
    T = invert(obs.T_cloud_table)
    R = T[:3, :3]
    return History(parsed.position @ R.T + T[:3, 3], parsed.force @ R.T, parsed.torque @ R.T, parsed.success)


def hypothesis_doc(obs, match, probability: float) -> dict:
    return {"object_id": match.object_id, "probability": float(probability),
            "pose": pose_doc(obs.T_cloud_table @ match.T_table_object), "score": match.score,
            "resting_pose": match.pose_index}


def grasp_docs(model: FusionModel, obs, fused: Fused, top_k: int) -> list[dict]:
    """The wire form of the ``top_k`` best fused grasps (cloud frame)."""
    out = []
    for i in fused.ranked()[:top_k]:
        pose = obs.T_cloud_table @ fused.poses[i]
        hyp = {k.split(":", 1)[1]: float(fused.shares[k][i] * np.nan_to_num(v[i])) for k, v in fused.evaluations.items()
               if k.startswith("recognition:")}
        out.append(AnswerGrasp(pose, fused.depth[i], fused.score[i], {
            "confidence": float(fused.confidence[i]),
            "contributions": {k: float(v[i]) for k, v in fused.contributions.items()},
            "source": fused.sources[i],
            "hypotheses": hyp,
        }).doc(model.gripper))
    return out


#: Built in a second thread while the cluster and the recognition hypotheses are: they read only
#: the observation's full-resolution scene, which nothing else touches.
SCENE_BUILT = ("classify", "prototypes")


def build_all(model: FusionModel, inputs: PlanInputs, names: list[str]) -> list:
    """Every requested representation, in request order; :data:`SCENE_BUILT` ones in one second
    thread beside the recognition (its registrations and the templates' march release the GIL)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        later = {n: pool.submit(BUILDERS[n], model, inputs) for n in names if n in SCENE_BUILT}
        now = {n: BUILDERS[n](model, inputs) for n in names if n not in SCENE_BUILT}
        return [r for n in names for r in (later[n].result() if n in later else now[n])]


def scored(model: FusionModel, fused: Fused) -> Fused:
    """``fused`` with the store's calibrated ``score`` of every pooled grasp (it then ranks by it)."""
    return replace(fused, score=model.score_model.score(fused))


def naive_grasps(model: FusionModel, inputs: PlanInputs, top_k: int) -> tuple[Candidates, np.ndarray]:
    """The naive planner's ``top_k`` grasps at their guarded stop (table frame) and their store
    quality: the top hypothesis's store grasps with quality > ``NAIVE_QUALITY``, best first."""
    top, _ = inputs.hypotheses(model)
    best = top[0]
    grasps = model.grasps(best.object_id)
    rows = grasps.rows(best.pose_index)
    rows = rows[grasps.quality[rows] > NAIVE_QUALITY]
    rows = rows[np.argsort(-grasps.quality[rows], kind="stable")][:top_k]
    stopped = executed(model, Candidates(best.T_table_object @ grasps.poses[rows], grasps.depth[rows],
                                         [{"representation": "recognition", "object_id": best.object_id, "grasp": int(r)}
                                          for r in rows]))
    return stopped, np.array([float(grasps.quality[s["grasp"]]) for s in stopped.sources])


def plan_naive(model: FusionModel, inputs: PlanInputs, top_k: int) -> dict:
    """[Brook11]'s naive planner: the top hypothesis's store grasps with quality > 0.9."""
    if not inputs.matches(model):
        return {"grasps": [], "hypotheses": [], "confidences": {}, "reason": "no store model matches the cluster"}
    top, probability = inputs.hypotheses(model)
    best = top[0]
    stopped, quality = naive_grasps(model, inputs, top_k)
    docs = []
    for T, depth, source, q in zip(stopped.poses, stopped.depth, stopped.sources, quality):
        docs.append(AnswerGrasp(inputs.obs.T_cloud_table @ T, depth, q, {
            "confidence": float(q), "contributions": {"recognition": float(q)}, "source": source,
            "hypotheses": {best.object_id: float(q)}}).doc(model.gripper))
    return {"grasps": docs, "hypotheses": [hypothesis_doc(inputs.obs, m, p) for m, p in zip(top, probability)],
            "confidences": {f"recognition:{best.object_id}": 1.0},
            "reason": None if docs else f"the top hypothesis {best.object_id} has no store grasp above {NAIVE_QUALITY}"}


def plan_cloud(model: FusionModel, points: np.ndarray, viewpoint: np.ndarray, *, representations=None,
               naive: bool = False, exclude_objects=None, history=None, top_k: int = DEFAULT_TOP_K, seed: int = DEFAULT_SEED,
               frame_id: str = "") -> dict:
    """Plan grasps for the object in a cloud (module text).

    Parameters
    ----------
    model : FusionModel
    points : (n, 3) float, metres, any frame — the object and the table under it
    viewpoint : (3,) float, metres, same frame
    representations : list of str, optional — subset of :data:`BUILDERS` (default: every one
        whose store-measured skill reaches ``MIN_DEFAULT_SKILL``, :func:`default_names`;
        ``history`` contributes only when attempts are sent)
    naive : bool — the naive planner instead of the collaborative one
    exclude_objects : list of str, optional — store ids removed from recognition and regression
    history : list of ``{"position", "force", "torque", "success"}``, optional — earlier attempts,
        the cloud's frame ([Veres20] conventions)
    top_k : int
    seed : int — segmentation and subsampling seed
    frame_id : str — echoed

    Returns
    -------
    dict ``{"grasps": [...], "hypotheses": [...], "confidences": {key: normalised C(r|o)},
    "reason", "frame_id"}``, best first; ``reason`` is null unless ``grasps`` is empty.

    Raises
    ------
    InputError
        Naming the field: ``cloud`` / ``cloud.viewpoint``, ``representations[i]``,
        ``exclude_objects[i]`` / ``exclude_objects`` (naive with every model excluded),
        ``history[i].<key>``, ``top_k``.
    """
    if not 1 <= int(top_k) <= MAX_PLAN_TOP_K:
        raise InputError("top_k", f"must be in 1…{MAX_PLAN_TOP_K}, got {top_k}")
    names, exclude = check_names(representations, model, exclude_objects)
    if naive and exclude >= set(model.object_ids):
        raise InputError("exclude_objects", "excludes every store model: the naive planner has nothing to recognise")
    obs = observe(points, viewpoint, seed)
    inputs = PlanInputs(obs=obs, names=names, exclude=exclude, history=table_history(history, obs), seed=seed)
    if naive:
        return {**plan_naive(model, inputs, int(top_k)), "frame_id": frame_id}
    fused = scored(model, fuse(build_all(model, inputs, names)))
    grasps = grasp_docs(model, obs, fused, int(top_k))
    hypotheses = []
    if "recognition" in names:
        top, probability = inputs.hypotheses(model)
        hypotheses = [hypothesis_doc(obs, m, p) for m, p in zip(top, probability)]
    return {"grasps": grasps, "hypotheses": hypotheses, "confidences": dict(fused.weights),
            "reason": None if grasps else "no representation proposed a grasp for this cluster", "frame_id": frame_id}
