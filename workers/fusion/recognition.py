"""The recognition representations: the cluster registered against every store model ([Brook11] §IV-A).

Per store model (its resting poses) and in the table frame of :mod:`workers.fusion.observation`:
(1) :func:`prune` keeps the ``max_models`` (model, pose) pairs whose height and footprint extents
are closest to the cluster's; (2) :func:`coarse_align` tries ``n_yaws`` yaws with translation-only
ICP steps in the table plane; (3) point-to-point ICP (open3d) from the best yaw, projected back
onto the table constraint (yaw about +z, horizontal translation); (4) raw score = the mean
distance of the cluster points to the model surface, metres, lower is better.

Simplification, named: the matcher explains the observed points only, as the paper's does
(docs/methods/fusion.md § Recognition).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from models_store.store import Store
from workers.fusion.cluster_planner import bounding_box
from workers.shared.geometry import invert
from workers.shared.resting import stable_poses

N_YAWS = 12
MAX_MODELS = 8
COARSE_STEPS = 10
PRUNE_YAWS_AFTER = 3
KEEP_YAWS = 3
#: Cluster points the coarse alignment uses (the ICP and the score use ``MAX_POINTS``).
COARSE_POINTS = 120
ICP_DISTANCE = 0.015
ICP_ITERATIONS = 30
MAX_POINTS = 300
MODEL_SAMPLES = 4000
#: Height tolerance of the prune: a cluster's top may sit below the model's (noise, dropout).
HEIGHT_TOLERANCE = (0.015, 0.15)  # absolute metres, relative to the model's height
FOOTPRINT_TOLERANCE = 0.02
#: Resting poses considered per model, and the up-direction angle under which one is the store's.
N_RESTING = 4
SAME_POSE_DEG = 10.0


@dataclass(frozen=True)
class RestingPose:
    """A model lying on the table: ``T_rest`` puts it on z = 0 with its centre of mass above the origin.

    Attributes
    ----------
    index : int — the store pose index it matches (its grasps were labelled resting so), −1 if none
    T_rest : (4, 4) float — ``T_table_object`` at yaw 0 and zero horizontal offset
    height : float, metres
    footprint : (2,) float, metres — major and minor extents of the footprint's principal axes
    """

    index: int
    T_rest: np.ndarray
    height: float
    footprint: np.ndarray


@dataclass
class ModelEntry:
    """One store model ready for registration (object frame)."""

    object_id: str
    index: int
    poses: list[RestingPose]
    scene: o3d.t.geometry.RaycastingScene = field(repr=False)
    samples: o3d.geometry.PointCloud = field(repr=False)


@dataclass(frozen=True)
class Match:
    """One registration result (a recognition hypothesis before calibration).

    Attributes
    ----------
    object_id : str
    object_index : int — manifest order
    pose_index : int — the store resting pose it was matched in (−1: one the store did not render)
    T_table_object : (4, 4) float
    score : float, metres — mean distance of the cluster to the model surface
    """

    object_id: str
    object_index: int
    pose_index: int
    T_table_object: np.ndarray
    score: float


def _footprint(points: np.ndarray) -> np.ndarray:
    return np.sort(bounding_box(points).extents[:2])[::-1]


def resting_transforms(mesh, n_poses: int = N_RESTING, seed: int = 0) -> np.ndarray:
    """``(k, 4, 4)`` canonical ``T_rest`` of the ``n_poses`` most probable resting poses of ``mesh``.

    :func:`models_store.build.sensor.stable_poses` (quasi-static toppling), with the yaw removed and
    the centre of mass above the origin. More than the store's own views use: a cluster may
    show the object in a resting pose the store did not render (mirror-image poses of a
    hammer are equally probable and the store keeps one).
    """
    out = []
    for T, _ in stable_poses(mesh, n_poses, np.random.default_rng(seed)):
        T = _rotz(-np.arctan2(T[1, 0], T[0, 0])) @ T
        T[:2, 3] -= (T[:3, :3] @ mesh.center_mass + T[:3, 3])[:2]
        out.append(T)
    return np.stack(out)


def store_pose_of(T_rest: np.ndarray, view_pose: np.ndarray, pose_index: np.ndarray) -> int:
    """The store pose index whose view has the same up direction (object frame) as ``T_rest``, or −1."""
    up = T_rest[2, :3]
    cos = view_pose[:, 2, :3] @ up
    best = int(np.argmax(cos))
    return int(pose_index[best]) if cos[best] > np.cos(np.deg2rad(SAME_POSE_DEG)) else -1


def load_models(store: Store, rests: dict[str, np.ndarray] | None = None, seed: int = 0) -> list[ModelEntry]:
    """Every store model with its resting poses and ray-casting scene.

    ``rests`` maps object id to its ``T_rest`` stack (the ``fusion`` stage stores them,
    :func:`resting_transforms`); without it they are computed here.
    """
    out = []
    for i, object_id in enumerate(store.object_ids):
        mesh = store.load_mesh(object_id)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        view_pose = np.asarray(store.object_array(object_id, "view_pose"))
        pose_index = np.asarray(store.object_array(object_id, "view_pose_index"))
        transforms = rests[object_id] if rests is not None else resting_transforms(mesh, seed=seed)
        poses = []
        for T in transforms:
            placed = vertices @ T[:3, :3].T + T[:3, 3]
            poses.append(RestingPose(store_pose_of(T, view_pose, pose_index), np.asarray(T, dtype=np.float64),
                                     float(placed[:, 2].max() - placed[:, 2].min()), _footprint(placed)))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        legacy = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                           o3d.utility.Vector3iVector(np.asarray(mesh.faces)))
        o3d.utility.random.seed(seed)
        samples = legacy.sample_points_uniformly(MODEL_SAMPLES)
        out.append(ModelEntry(object_id, i, poses, scene, samples))
    return out


def _rotz(angle: float | np.ndarray) -> np.ndarray:
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    T = np.zeros(angle.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
    T[..., 2, 2] = T[..., 3, 3] = 1.0
    return T


def prune(cluster: np.ndarray, models: list[ModelEntry], max_models: int = MAX_MODELS) -> list[tuple[ModelEntry, RestingPose]]:
    """The ``max_models`` (model, resting pose) pairs whose descriptors best fit the cluster (step 1).

    A pair is kept only if the cluster's height lies within the tolerance of the model's and
    the cluster's footprint is not wider than the model's (plus ``FOOTPRINT_TOLERANCE``).
    """
    height = float(np.percentile(cluster[:, 2], 98))
    foot = _footprint(cluster)
    ranked = []
    for model in models:
        for pose in model.poses:
            tolerance = max(HEIGHT_TOLERANCE[0], HEIGHT_TOLERANCE[1] * pose.height)
            excess = np.maximum(foot - pose.footprint, 0.0)
            if abs(height - pose.height) > tolerance or (excess > FOOTPRINT_TOLERANCE).any():
                continue
            ranked.append((abs(height - pose.height) / tolerance + excess.sum() / FOOTPRINT_TOLERANCE, model, pose))
    ranked.sort(key=lambda r: r[0])
    return [(m, p) for _, m, p in ranked[:max_models]]


def mean_distance(model: ModelEntry, points: np.ndarray, T_table_object: np.ndarray) -> np.ndarray:
    """Mean distance (m) of table-frame ``points (k, 3)`` to the model surface, per pose ``(..., 4, 4)``."""
    T = np.asarray(T_table_object, dtype=np.float64)
    inv = invert(T.reshape(-1, 4, 4))
    local = points @ inv[:, :3, :3].transpose(0, 2, 1) + inv[:, None, :3, 3]
    d = model.scene.compute_distance(o3d.core.Tensor(local.reshape(-1, 3).astype(np.float32))).numpy()
    return d.reshape(len(inv), len(points)).mean(axis=1).reshape(T.shape[:-2])


def coarse_align(model: ModelEntry, pose: RestingPose, points: np.ndarray, n_yaws: int = N_YAWS,
                 steps: int = COARSE_STEPS) -> np.ndarray:
    """Model poses ``(KEEP_YAWS, 4, 4)`` after planar ICP from ``n_yaws`` starting yaws (step 2).

    Every start rests the model on the table under the cluster's centroid at one of
    ``n_yaws`` yaws; each step takes the closest model point of every cluster point
    (``RaycastingScene.compute_closest_points``) and solves the best rigid motion in the table
    plane (yaw and horizontal translation, 2-D Procrustes), all starts at once.
    """
    T = _rotz(2 * np.pi * np.arange(n_yaws) / n_yaws) @ pose.T_rest
    T[:, :2, 3] += points[:, :2].mean(axis=0)
    for step in range(steps):
        if step == PRUNE_YAWS_AFTER:  # the starts that have not found the surface by now will not
            T = T[np.argsort(mean_distance(model, points, T))[:KEEP_YAWS]]
        inv = invert(T)
        # stacked matmul, not einsum: the same sums, faster on these small stacks (docs/methods/fusion.md)
        local = points @ inv[:, :3, :3].transpose(0, 2, 1) + inv[:, None, :3, 3]
        closest = model.scene.compute_closest_points(o3d.core.Tensor(local.reshape(-1, 3).astype(np.float32)))
        target = closest["points"].numpy().reshape(local.shape).astype(np.float64)
        q = (target @ T[:, :3, :3].transpose(0, 2, 1))[..., :2] + T[:, None, :2, 3]  # model points, table xy
        p = np.broadcast_to(points[None, :, :2], q.shape)
        pc, qc = p - p.mean(axis=1, keepdims=True), q - q.mean(axis=1, keepdims=True)
        # the motion A taking the cluster onto the model; the model moves by its inverse
        phi = np.arctan2((pc[..., 0] * qc[..., 1] - pc[..., 1] * qc[..., 0]).sum(axis=1),
                         (pc[..., 0] * qc[..., 0] + pc[..., 1] * qc[..., 1]).sum(axis=1))
        A = _rotz(phi)
        A[:, :2, 3] = q.mean(axis=1) - (A[:, :2, :2] @ p.mean(axis=1)[..., None])[..., 0]
        T = invert(A) @ T
    return T


def refine(model: ModelEntry, points: np.ndarray, T_init: np.ndarray) -> np.ndarray:
    """open3d point-to-point ICP from ``T_init``, projected onto the resting constraint (step 3)."""
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    # register the cluster onto the model: the transform maps table -> object frame
    result = o3d.pipelines.registration.registration_icp(
        source, model.samples, ICP_DISTANCE, invert(T_init),
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=ICP_ITERATIONS))
    T = invert(np.asarray(result.transformation))
    yaw = np.arctan2(*(T[:3, :3] @ T_init[:3, :3].T)[[1, 0], 0])
    out = _rotz(yaw) @ T_init
    centre = np.asarray(model.samples.get_center())  # object frame: keep where ICP put the model's centre
    out[:2, 3] = (T[:3, :3] @ centre + T[:3, 3] - out[:3, :3] @ centre)[:2]
    out[2, 3] = T_init[2, 3]
    return out


def register(points: np.ndarray, pairs: list[tuple[ModelEntry, RestingPose]], n_yaws: int = N_YAWS) -> list[Match]:
    """Coarse alignment, ICP and the raw score of every (model, resting pose) pair (steps 2–4), best first.

    One match per model (its best resting pose); ``points (k, 3)`` table frame, at most
    ``MAX_POINTS``.
    """
    best: dict[str, Match] = {}
    for model, pose in pairs:
        coarse = coarse_align(model, pose, points[:COARSE_POINTS], n_yaws)
        T0 = coarse[int(np.argmin(mean_distance(model, points, coarse)))]
        candidates = np.stack([T0, refine(model, points, T0)])
        scores = mean_distance(model, points, candidates)
        k = int(np.argmin(scores))
        match = Match(model.object_id, model.index, pose.index, candidates[k], float(scores[k]))
        if model.object_id not in best or match.score < best[model.object_id].score:
            best[model.object_id] = match
    return sorted(best.values(), key=lambda m: m.score)


def subsample(cluster: np.ndarray, seed: int = 0) -> np.ndarray:
    """At most ``MAX_POINTS`` cluster points, a fixed-seed random subset (random order: any prefix is a subsample too)."""
    if len(cluster) <= MAX_POINTS:
        return cluster[np.random.default_rng(seed).permutation(len(cluster))]
    return cluster[np.random.default_rng(seed).choice(len(cluster), MAX_POINTS, replace=False)]


def recognise(cluster: np.ndarray, models: list[ModelEntry], *, max_models: int = MAX_MODELS,
              n_yaws: int = N_YAWS, seed: int = 0) -> list[Match]:
    """Register the cluster against the store models (steps 1–4), best (lowest score) first.

    Parameters
    ----------
    cluster : (k, 3) float, metres, table frame
    models : the entries of :func:`load_models` to consider (exclusions already removed)
    max_models : int — (model, pose) pairs kept by the prune
    n_yaws : int — yaws of the coarse alignment
    seed : int — the subsample of at most ``MAX_POINTS`` cluster points
    """
    points = subsample(cluster, seed)
    return register(points, prune(points, models, max_models), n_yaws)
