"""The observed object in the table frame: what every fusion representation reasons about.

[Brook11] §II assumes "the segmentation problem is solved": planar segmentation and Euclidean
clustering separate the object from its support. Here :func:`workers.shared.scene.segment_scene`
(RANSAC table + DBSCAN) does it, the largest cluster is the target, and a *table frame* is
built on the fitted plane: +z the plane normal (towards the sensor), origin the cluster's
centroid dropped onto the plane, +x the horizontal direction away from the viewpoint. Store
models rest on z = 0 of their own table frame, so recognition and the cluster planner both work
in this frame; poses go back to the cloud's frame with ``T_cloud_table``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models_store.errors import InputError
from workers.shared.geometry import invert, normalize, transform_points
from workers.shared.observation import SceneObservation
from workers.shared.scene import Plane, SceneParams, Segmentation, check_cloud, segment_scene, voxel_thin

#: Fewest cluster points the planner accepts (recognition and the box fit need a surface).
MIN_CLUSTER_POINTS = 50
#: Cell of the thinning before segmentation, metres.
VOXEL = 0.004
#: The segmentation of :mod:`workers.shared.scene`, its RANSAC hypotheses scored on 5,000 points
#: (the thinned table holds a few thousand; more samples only cost time), on the cloud
#: :func:`thinned` already thinned (its own thinning, at the same voxel, would keep it whole).
SEGMENTATION = SceneParams(ransac_sample=5000, voxel=0.0)


@dataclass(frozen=True)
class Observation:
    """One segmented object.

    Attributes
    ----------
    cluster : (k, 3) float, metres, table frame
        The object's observed points, thinned (z = height above the table).
    viewpoint : (3,) float, metres, table frame
    T_cloud_table : (4, 4) float
        Table frame in the request's (cloud) frame.
    cloud_points : (n, 3) float, metres, cloud frame
        The whole request cloud (the template classifier needs the table around the object).
    cloud_viewpoint : (3,) float, cloud frame
    table : Plane, cloud frame — the fitted table plane
    cloud_table : (n,) bool — the points of ``cloud_points`` on the table (within
        ``table_threshold`` of it)
    cloud_cluster : (c,) int, ascending — the object at full resolution: the indices into
        ``cloud_points`` of every point in a voxel of the thinned cluster, above ``min_height``
    """

    cluster: np.ndarray
    viewpoint: np.ndarray
    T_cloud_table: np.ndarray
    cloud_points: np.ndarray
    cloud_viewpoint: np.ndarray
    table: Plane
    cloud_table: np.ndarray
    cloud_cluster: np.ndarray

    def to_cloud(self, poses: np.ndarray) -> np.ndarray:
        """Table-frame poses ``(m, 4, 4)`` in the cloud frame."""
        return self.T_cloud_table @ poses

    def cloud_segmentation(self) -> Segmentation:
        """The observed object at the request cloud's full resolution, as the template classifier
        and the prototype fit take a segmentation: the table plane this observation found and one
        cluster, :attr:`cloud_cluster`.

        Decision: the planner's methods propose grasps on the object the plan is about, not on
        every object of the scene (a full-resolution ``segment_scene`` of its own would give them
        every cluster, and cost a second RANSAC and DBSCAN, the largest single part of a plan).
        """
        return Segmentation(table=self.table, table_mask=self.cloud_table, clusters=[self.cloud_cluster])

    def scene(self, seed: int) -> SceneObservation:
        """The request's observation as the template classifier and the prototype fit read it:
        the checked cloud with :meth:`cloud_segmentation` (``seed`` seeds their sampling)."""
        return SceneObservation(self.cloud_points, self.cloud_viewpoint, int(seed),
                                _segmentation=self.cloud_segmentation())


def table_frame(normal: np.ndarray, origin: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """``T_cloud_table``: +z ``normal``, +x horizontal away from ``viewpoint``, origin ``origin``.

    Parameters
    ----------
    normal : (3,) float, unit, cloud frame
    origin : (3,) float, metres, a point on the plane
    viewpoint : (3,) float, metres
    """
    z = normalize(np.asarray(normal, dtype=np.float64))
    away = origin - viewpoint
    x = away - (away @ z) * z
    if np.linalg.norm(x) < 1e-9:  # looking straight down: any horizontal axis
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x = normalize(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


def thinned(points: np.ndarray, voxel: float = VOXEL) -> tuple[np.ndarray, np.ndarray]:
    """:func:`workers.shared.scene.voxel_thin` at the planner's ``VOXEL``.

    A 640×480 view holds ~60k points at 1–2 mm spacing; recognition and the cluster planner
    use a few hundred (deterministic: no random draw).
    """
    return voxel_thin(points, voxel)


def observe(points: np.ndarray, viewpoint: np.ndarray, seed: int = 0) -> Observation:
    """Segment the request cloud and express its largest object cluster in a table frame.

    Parameters
    ----------
    points : (n, 3) float, metres, cloud frame — the object and the table it stands on
    viewpoint : (3,) float, metres, cloud frame
    seed : int — RANSAC seed

    Raises
    ------
    InputError
        ``cloud`` / ``cloud.viewpoint`` (see :func:`workers.shared.scene.segment_scene`), or
        ``cloud`` when the object cluster has fewer than :data:`MIN_CLUSTER_POINTS` points.
    """
    points, viewpoint = check_cloud(points, viewpoint)
    keep, cell = thinned(points)
    thin = points[keep]
    scene = segment_scene(thin, viewpoint, seed, SEGMENTATION)
    cluster = thin[scene.clusters[0]]
    if len(cluster) < MIN_CLUSTER_POINTS:
        raise InputError("cloud", f"the object cluster has {len(cluster)} points; the planner needs at least "
                                  f"{MIN_CLUSTER_POINTS}")
    centre = cluster.mean(axis=0)
    origin = centre - scene.table.height(centre[None])[0] * scene.table.normal
    T = table_frame(scene.table.normal, origin, viewpoint)
    T_table_cloud = invert(T)
    in_cluster = np.zeros(len(keep), dtype=bool)
    in_cluster[scene.clusters[0]] = True
    height = scene.table.height(points)  # one pass over the full cloud for both of these
    full = np.flatnonzero(in_cluster[cell] & (height > SEGMENTATION.min_height))
    return Observation(cluster=transform_points(T_table_cloud, cluster),
                       viewpoint=transform_points(T_table_cloud, viewpoint[None])[0],
                       T_cloud_table=T, cloud_points=points, cloud_viewpoint=viewpoint, table=scene.table,
                       cloud_table=np.abs(height) < SEGMENTATION.table_threshold, cloud_cluster=full)
