"""Shape retrieval: the training exemplars locally similar to a query grasp ([Bohg16] §IV-D, eq. 4, 9).

A query template Φ_g reaches one leaf ``b_{m*,t}`` per tree; the retrieved set is the union
of their training exemplars, ``S = ∪_t L_{m*,t}`` (eq. 9, the forest's adaptive
nearest-neighbour set of eq. 4). Each exemplar ``e`` carries ``weight_e = |{t : e ∈ L_{m*,t}}| / T``
and its object's mesh placed in the query's frame by ``T_query_object = T_query_grasp ·
inv(T_object_grasp)`` ([Bohg16] §V-D-1). From S: the category distribution, optionally points
sampled from the weighted mixture of placed meshes, and the positive-only filter of [Bohg16]
Fig. 9. Details: docs/methods/classify.md § Shape retrieval.

:func:`retrieve_cloud` is the one function behind ``graspdb retrieve``, the ``retrieve``
worker task and ``POST /v1/shapes/retrieve``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh
from sklearn.ensemble import RandomForestClassifier

from graspdb.defaults import DEFAULT_CANDIDATES, DEFAULT_EXEMPLARS
from models_store.errors import InputError
from workers.classify.leaf_index import LeafIndex
from workers.classify.service import ScoredGrasps, TemplateClassifier, grasp_doc, score_scene
from workers.shared.geometry import invert
from workers.shared.observation import SceneObservation


def retrieved_set(forest: RandomForestClassifier, index: LeafIndex, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S of one query ([Bohg16] eq. 9) and each member's weight.

    Parameters
    ----------
    forest : RandomForestClassifier
    index : LeafIndex
        ``forest``'s leaf index.
    features : (f,) float
        The query's probe features Φ_g.

    Returns
    -------
    exemplar : (k,) int64
        Store exemplar rows, ascending.
    weight : (k,) float
        Fraction of the trees whose reached leaf holds each.
    """
    leaves = forest.apply(np.asarray(features, dtype=np.float32).reshape(1, -1))[0]
    exemplar, shared = index.retrieve(leaves)
    return exemplar, shared / index.n_trees


def template_frames(grasps: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """The template frames ``(k, 4, 4)`` of grasps ``(k, 4, 4)``: each moved back by its TCP depth ``(k,)`` along −z.

    The template origin lies on the observed surface ``depth`` in front of the TCP; grasps
    stopped at different depths by the table share it.
    """
    out = np.array(grasps, dtype=np.float64)
    out[:, :3, 3] -= np.asarray(depth, dtype=np.float64)[:, None] * out[:, :3, 2]
    return out


def exemplar_transforms(query: np.ndarray, exemplar_templates: np.ndarray) -> np.ndarray:
    """``T_query_object = T_query_template · inv(T_object_template)`` per exemplar ([Bohg16] §IV-D).

    Aligned at the template frames (origin on the surface), not at the TCPs: a query grasp and
    an exemplar stopped at different depths above their tables still put the surface where
    both templates saw it.

    Parameters
    ----------
    query : (4, 4) float
        The query grasp's template frame, the cloud's frame.
    exemplar_templates : (k, 4, 4) float
        Each exemplar's template frame in its object's frame.

    Returns
    -------
    (k, 4, 4) float
        Maps the exemplar object's mesh (object frame) into the cloud's frame.
    """
    return np.asarray(query, dtype=np.float64) @ invert(np.asarray(exemplar_templates, dtype=np.float64))


def category_distribution(categories: np.ndarray, weights: np.ndarray) -> dict[str, float]:
    """``{category: Σ weight / Σ all weights}``, largest first (empty for an empty set)."""
    total = float(np.sum(weights))
    if total <= 0:
        return {}
    names, inverse = np.unique(np.asarray(categories), return_inverse=True)
    mass = np.bincount(inverse, weights=weights) / total
    order = np.lexsort((names, -mass))
    return {str(names[i]): float(mass[i]) for i in order}


def sample_shape(mesh_of: Callable[[int], trimesh.Trimesh], objects: np.ndarray, transforms: np.ndarray,
                 weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points from the shape distribution: the placed meshes mixed by ``weights``.

    Parameters
    ----------
    mesh_of : callable ``object index -> trimesh.Trimesh``
        An object's mesh, object frame.
    objects : (k,) int
        Each exemplar's object.
    transforms : (k, 4, 4) float
        :func:`exemplar_transforms`.
    weights : (k,) float
    n : int
    rng : numpy Generator

    Returns
    -------
    (n, 3) float, metres, the query's frame
        Area-uniform surface samples; exemplar ``e`` contributes a multinomial share ∝
        weight_e. Each object's mesh is sampled once for all its exemplars.
    """
    if n <= 0 or not len(objects):
        return np.empty((0, 3))
    counts = rng.multinomial(n, np.asarray(weights, dtype=np.float64) / np.sum(weights))
    owner = np.repeat(np.arange(len(objects)), counts)  # exemplar of each point
    local = np.empty((n, 3))
    point_object = np.asarray(objects)[owner]
    for o in np.unique(point_object):
        mine = np.flatnonzero(point_object == o)
        local[mine] = trimesh.sample.sample_surface(mesh_of(int(o)), len(mine), seed=int(rng.integers(2**31)))[0]
    T = np.asarray(transforms, dtype=np.float64)[owner]
    return np.einsum("nij,nj->ni", T[:, :3, :3], local) + T[:, :3, 3]


def retrieve_grasp(model: TemplateClassifier, scored: ScoredGrasps, i: int, *, positive_only: bool = False,
                   sample_points: int = 0, max_exemplars: int = DEFAULT_EXEMPLARS,
                   rng: np.random.Generator | None = None) -> dict:
    """The retrieval result of grasp ``i`` of a scored scene.

    Returns
    -------
    dict
        ``{"grasp", "exemplars": [{"object_id", "category", "set", "view", "weight", "label",
        "probability", "transform"}, …] (by weight, at most max_exemplars), "n_exemplars",
        "categories", "points"}``.
    """
    s = int(scored.standoff[i])
    table = model.exemplars
    exemplar, weight = retrieved_set(model.forests[s], model.leaves[s], scored.features[scored.feature_row[i]])
    label = np.asarray(table.label[exemplar, s])
    if positive_only:
        keep = label == 1
        exemplar, weight, label = exemplar[keep], weight[keep], label[keep]
    objects = np.asarray(table.object[exemplar])
    query = template_frames(scored.poses[i][None], scored.depth[i:i + 1])[0]
    depth = np.nan_to_num(np.asarray(table.depth[exemplar, s], dtype=np.float64), nan=float(model.standoffs[s]))
    transforms = exemplar_transforms(query, template_frames(table.grasp_matrix[exemplar, s], depth))
    order = np.lexsort((exemplar, -weight))[: int(max_exemplars)]
    probability = np.asarray(table.probability[exemplar, s])
    views = np.asarray(table.view[exemplar])
    listed = [{
        "object_id": str(table.object_ids[objects[j]]),
        "category": str(table.object_category[objects[j]]),
        "set": str(table.object_set[objects[j]]),
        "view": int(views[j]),
        "weight": float(weight[j]),
        "label": int(label[j]),
        "probability": float(probability[j]),
        "transform": transforms[j].tolist(),
    } for j in order]
    rng = np.random.default_rng(0) if rng is None else rng
    points = sample_shape(model.mesh, objects, transforms, weight, int(sample_points), rng)
    return {
        "grasp": grasp_doc(model, scored, i),
        "exemplars": listed,
        "n_exemplars": int(len(exemplar)),
        "categories": category_distribution(table.object_category[objects], weight),
        "points": points.tolist(),
    }


def retrieve_cloud(model: TemplateClassifier, points: np.ndarray, viewpoint: np.ndarray, *,
                   grasps: list[dict] | None = None, positive_only: bool = False, sample_points: int = 0,
                   max_exemplars: int = DEFAULT_EXEMPLARS, max_candidates: int = DEFAULT_CANDIDATES, seed: int = 0,
                   frame_id: str = "") -> dict:
    """Retrieval for the client's grasps, or for the scene's top classified grasp.

    Parameters
    ----------
    model : TemplateClassifier
    points : (n, 3) float, metres
    viewpoint : (3,) float, metres
    grasps : list of {"position", "orientation"}, optional
        Hand poses at closing; default: the best grasp of :func:`workers.classify.service.classify_cloud`.
    positive_only : bool
        Keep only exemplars with a positive grasp label ([Bohg16] Fig. 9).
    sample_points : int
        Points to sample from each result's shape distribution (0: none).
    max_exemplars : int
        Exemplars listed per result.
    max_candidates : int
        As :func:`workers.classify.service.score_scene` (used when ``grasps`` is None).
    seed : int
        Seed of the segmentation, the origin sampling and the shape samples.
    frame_id : str
        Echoed.

    Returns
    -------
    dict
        ``{"results": [retrieve_grasp(…) per grasp], "frame_id"}``.
    """
    for name, value in (("sample_points", sample_points), ("max_exemplars", max_exemplars)):
        if int(value) < 0:
            raise InputError(name, f"must be at least 0, got {value}")
    scored = score_scene(model, SceneObservation.checked(points, viewpoint, seed), grasps=grasps,
                         max_candidates=max_candidates)
    which = range(len(scored.poses)) if grasps is not None else scored.ranked()[:1]
    rng = np.random.default_rng([seed, 2])
    results = [retrieve_grasp(model, scored, int(i), positive_only=positive_only, sample_points=sample_points,
                              max_exemplars=max_exemplars, rng=rng) for i in which]
    return {"results": results, "frame_id": frame_id}
