"""Scene segmentation: the table plane by RANSAC, the objects on it by DBSCAN ([Bohg16] Fig. 1).

In the cloud's frame, metres: (1) the table is the plane with the most inliers among
``ransac_iterations`` random triples, refined by least squares, its normal towards the viewpoint;
(2) object points lie more than ``min_height`` above it; (3) DBSCAN (open3d ``cluster_dbscan``)
clusters them, dropping clusters under ``MIN_TEMPLATE_POINTS``. Bad scenes raise
:class:`InputError` naming the field. Steps 1 and 3 run on the cloud thinned to one point a
``voxel`` (the method's resolution, not the sensor's); the answer is at full resolution.

Simplification, named: the table is the *largest* plane of the cloud
(docs/methods/shared.md § Scene segmentation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull, QhullError

from models_store.errors import InputError
from workers.jit import parallel_kernel, serial_kernel
from workers.shared.checks import check_xyz

#: Observed points a template's disk needs for its channels to describe a surface; also the
#: smallest cluster counted as an object (the store build skips views with fewer).
MIN_TEMPLATE_POINTS = 30
#: Widest half-angle (degrees) a sensor's view can span from its viewpoint; points spread
#: wider than this around the viewpoint cannot be one depth image taken from there.
MAX_VIEW_HALF_ANGLE_DEG = 80.0


@dataclass(frozen=True)
class SceneParams:
    """Segmentation parameters (metres).

    Attributes
    ----------
    table_threshold : float
        RANSAC inlier distance to the plane (≈ 3σ of the sensor's axial noise at 1 m).
    ransac_iterations : int
        Random plane hypotheses.
    ransac_sample : int
        Points the hypotheses are scored on.
    min_table_points : int
        Fewest inliers a plane needs to count as the table.
    min_height : float
        Points higher than this above the table are object points.
    cluster_eps : float
        DBSCAN neighbourhood radius.
    cluster_min_points : int
        DBSCAN core-point neighbour count (of thinned points).
    voxel : float
        Cell of the thinning the plane fit and DBSCAN run on (:func:`voxel_thin`); 0: none.
        A quarter of ``cluster_eps`` keeps a surface's DBSCAN neighbourhood ≈ 40 cells.
    """

    table_threshold: float = 0.006
    ransac_iterations: int = 256
    ransac_sample: int = 20000
    min_table_points: int = 200
    min_height: float = 0.008
    cluster_eps: float = 0.015
    cluster_min_points: int = 10
    voxel: float = 0.004


@dataclass(frozen=True)
class Plane:
    """The plane ``normal · p + offset = 0``; ``normal`` (3,) unit, towards the viewpoint."""

    normal: np.ndarray
    offset: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance ``(n,)`` of ``points (n, 3)`` above the plane, metres."""
        return points @ self.normal + self.offset


@dataclass(frozen=True)
class Segmentation:
    """A segmented scene.

    Attributes
    ----------
    table : Plane
    table_mask : (n,) bool
        RANSAC inliers of the table.
    clusters : list of (k_i,) int64
        Point indices of each object cluster, largest first.
    """

    table: Plane
    table_mask: np.ndarray
    clusters: list[np.ndarray]

    @property
    def object_points(self) -> np.ndarray:
        """(k,) int64, indices of every clustered point, ascending."""
        return np.sort(np.concatenate(self.clusters))


@serial_kernel
def view_spread(points: np.ndarray, viewpoint: np.ndarray) -> tuple[float, float]:
    """The nearest point's distance from ``viewpoint`` (metres) and the smallest cosine between a
    point's ray and the mean viewing direction (of the unit rays), in two passes over ``points (n, 3)``.

    The widest angle of the view from that direction is the arccos of the cosine.
    """
    nearest = np.inf
    mean = np.zeros(3)
    for i in range(points.shape[0]):
        a, b, c = points[i, 0] - viewpoint[0], points[i, 1] - viewpoint[1], points[i, 2] - viewpoint[2]
        d = np.sqrt(a * a + b * b + c * c)
        nearest = min(nearest, d)
        if d > 0:
            mean[0] += a / d
            mean[1] += b / d
            mean[2] += c / d
    norm = np.sqrt(mean[0] ** 2 + mean[1] ** 2 + mean[2] ** 2)
    if norm == 0 or nearest == 0:
        return nearest, -1.0
    cosine = 1.0
    for i in range(points.shape[0]):
        a, b, c = points[i, 0] - viewpoint[0], points[i, 1] - viewpoint[1], points[i, 2] - viewpoint[2]
        cosine = min(cosine, (a * mean[0] + b * mean[1] + c * mean[2]) / (norm * np.sqrt(a * a + b * b + c * c)))
    return nearest, cosine


def check_cloud(points: np.ndarray, viewpoint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cloud and viewpoint as float64 arrays, or InputError naming what is wrong.

    Parameters
    ----------
    points : (n, 3) float, metres
    viewpoint : (3,) float, metres, the cloud's frame
    """
    points = np.asarray(points, dtype=np.float64)
    check_xyz(points, "cloud")
    if len(points) < MIN_TEMPLATE_POINTS:
        raise InputError("cloud", f"{len(points)} points; a template needs at least {MIN_TEMPLATE_POINTS}")
    if viewpoint is None:
        raise InputError("cloud.viewpoint", "required: the sensor origin the cloud was seen from")
    viewpoint = np.asarray(viewpoint, dtype=np.float64)
    if viewpoint.shape != (3,) or not np.isfinite(viewpoint).all():
        raise InputError("cloud.viewpoint", f"expected three finite numbers [x, y, z], got {viewpoint.tolist()}")
    nearest, cosine = view_spread(points, viewpoint)
    if nearest < 1e-6:
        raise InputError("cloud.viewpoint", "coincides with an observed point")
    spread = float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))
    if spread > MAX_VIEW_HALF_ANGLE_DEG:
        raise InputError(
            "cloud.viewpoint",
            f"points lie up to {spread:.0f}° from the mean viewing direction (a sensor sees less than "
            f"{MAX_VIEW_HALF_ANGLE_DEG:.0f}°): the viewpoint is inside the object or not where the cloud was seen from",
        )
    return points, viewpoint


@parallel_kernel
def inlier_counts(points: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float) -> np.ndarray:
    """``(h,)`` int: points ``(n, 3)`` within ``threshold`` of each plane ``n·x + d = 0`` (``normals (h, 3)``, ``offsets (h,)``).

    The RANSAC score, counted in one compiled pass (no ``(n, h)`` distance matrix).
    """
    out = np.zeros(normals.shape[0], dtype=np.int64)
    for h in numba.prange(normals.shape[0]):
        a, b, c, d = normals[h, 0], normals[h, 1], normals[h, 2], offsets[h]
        count = 0
        for i in range(points.shape[0]):
            if abs(points[i, 0] * a + points[i, 1] * b + points[i, 2] * c + d) < threshold:
                count += 1
        out[h] = count
    return out


@serial_kernel
def _first_of_cells(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kernel of :func:`voxel_thin`: ``cells (n, 3)`` int64 → first index of each distinct cell, each row's cell.

    One pass with an open-addressing hash table (no sort); cells are numbered in order of first appearance.
    """
    n = cells.shape[0]
    bits = 1
    while (1 << bits) < 2 * n:
        bits += 1
    mask = (1 << bits) - 1
    slot_cell = np.empty((1 << bits, 3), dtype=np.int64)
    slot_id = np.full(1 << bits, -1, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    cell = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        a, b, c = cells[i, 0], cells[i, 1], cells[i, 2]
        h = ((a * 73856093) ^ (b * 19349663) ^ (c * 83492791)) & mask
        while True:
            k = slot_id[h]
            if k < 0:
                slot_id[h] = m
                slot_cell[h, 0], slot_cell[h, 1], slot_cell[h, 2] = a, b, c
                first[m] = i
                cell[i] = m
                m += 1
                break
            if slot_cell[h, 0] == a and slot_cell[h, 1] == b and slot_cell[h, 2] == c:
                cell[i] = k
                break
            h = (h + 1) & mask
    return first[:m].copy(), cell


def voxel_thin(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """One point per ``voxel`` cell of the grid ``floor(p / voxel)`` (the first in cloud order), and every point's cell.

    The grid is absolute, so thinning a thinned cloud again at the same ``voxel`` keeps it whole.

    Parameters
    ----------
    points : (n, 3) float, metres
    voxel : float, metres; 0 keeps every point

    Returns
    -------
    keep : (m,) int, ascending — indices of the kept points
    cell : (n,) int — each point's cell as an index into ``keep`` (``keep[cell[i]]`` represents point ``i``)
    """
    if voxel <= 0 or len(points) == 0:
        return np.arange(len(points)), np.arange(len(points))
    return _first_of_cells(np.floor(np.asarray(points) / voxel).astype(np.int64))


def ransac_plane(points: np.ndarray, viewpoint: np.ndarray, rng: np.random.Generator,
                 params: SceneParams = SceneParams()) -> Plane:
    """The dominant plane of ``points (n, 3)`` by RANSAC and a least-squares refit of its inliers, normal towards the viewpoint."""
    n = len(points)
    sample = points[rng.choice(n, size=min(n, params.ransac_sample), replace=False)]
    triples = points[rng.integers(0, n, size=(params.ransac_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-9
    if not ok.any():
        raise InputError("cloud", "the points are (nearly) collinear: no table plane")
    normals = normals[ok] / length[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[ok, 0])
    score = inlier_counts(np.ascontiguousarray(sample), normals, offsets, params.table_threshold)
    best = int(np.argmax(score))
    near = np.abs(points @ normals[best] + offsets[best]) < params.table_threshold
    centre = points[near].mean(axis=0)
    normal = np.linalg.svd(points[near] - centre, full_matrices=False)[2][2]  # least-squares refit
    if normal @ (viewpoint - centre) < 0:
        normal = -normal
    return Plane(normal=normal, offset=float(-normal @ centre))


def fit_table_plane(points: np.ndarray, viewpoint: np.ndarray, rng: np.random.Generator,
                    params: SceneParams = SceneParams()) -> tuple[Plane, np.ndarray]:
    """The dominant plane (:func:`ransac_plane` of the cloud thinned to one point a ``params.voxel``).

    Returns
    -------
    plane : Plane
    inliers : (n,) bool
        Points of the full cloud within ``table_threshold`` of the refined plane.
    """
    plane = ransac_plane(points[voxel_thin(points, params.voxel)[0]], viewpoint, rng, params)
    inliers = np.abs(plane.height(points)) < params.table_threshold
    if inliers.sum() < params.min_table_points:
        raise InputError("cloud", f"no table plane: the largest plane holds {int(inliers.sum())} points, "
                                  f"fewer than {params.min_table_points}")
    return plane, inliers


def cluster_objects(points: np.ndarray, params: SceneParams = SceneParams()) -> list[np.ndarray]:
    """DBSCAN clusters of ``points (k, 3)`` with at least ``MIN_TEMPLATE_POINTS`` points, largest first.

    DBSCAN runs on the points thinned to one a ``params.voxel``; a cluster is every point whose
    cell's point it holds, counted at full resolution. Returns index arrays into ``points``.
    """
    keep, cell = voxel_thin(points, params.voxel)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[keep]))
    labels = np.asarray(pcd.cluster_dbscan(eps=params.cluster_eps, min_points=params.cluster_min_points))[cell]
    counts = np.bincount(labels[labels >= 0]) if (labels >= 0).any() else np.zeros(0, dtype=np.int64)
    keep = [c for c in np.argsort(-counts, kind="stable") if counts[c] >= MIN_TEMPLATE_POINTS]
    return [np.flatnonzero(labels == c) for c in keep]


def viewpoint_inside(cluster: np.ndarray, table: Plane, viewpoint: np.ndarray) -> bool:
    """Whether ``viewpoint`` lies in the convex hull of ``cluster (k, 3)`` and its footprint on the table."""
    footprint = cluster - np.outer(table.height(cluster), table.normal)
    try:
        hull = ConvexHull(np.concatenate([cluster, footprint]))
    except QhullError:  # a flat cluster has no volume to be inside
        return False
    return bool((hull.equations[:, :3] @ viewpoint + hull.equations[:, 3] <= 0).all())


def segment_scene(points: np.ndarray, viewpoint: np.ndarray, seed: int = 0,
                  params: SceneParams = SceneParams()) -> Segmentation:
    """Table plane and object clusters of a checked cloud (:func:`check_cloud`).

    Parameters
    ----------
    points : (n, 3) float, metres, any frame
    viewpoint : (3,) float, metres, same frame
    seed : int
        Seed of the RANSAC hypotheses.

    Raises
    ------
    InputError
        ``cloud``: no table plane, or no object above it; ``cloud.viewpoint``: in the table
        plane or inside an object.
    """
    plane, table_mask = fit_table_plane(points, viewpoint, np.random.default_rng(seed), params)
    if plane.height(viewpoint[None])[0] < params.min_height:
        raise InputError("cloud.viewpoint", "lies in the table plane: a sensor there sees no object on it")
    above = np.flatnonzero(plane.height(points) > params.min_height)
    clusters = [above[c] for c in cluster_objects(points[above], params)] if len(above) else []
    if not clusters:
        raise InputError(
            "cloud", f"no object on the table: {int(table_mask.sum())} of {len(points)} points lie on the table "
                     f"plane and no cluster of {MIN_TEMPLATE_POINTS}+ points is above it")
    if any(viewpoint_inside(points[c], plane, viewpoint) for c in clusters):
        raise InputError("cloud.viewpoint", "lies inside an object on the table")
    return Segmentation(table=plane, table_mask=table_mask, clusters=clusters)


def segment_labels(scene: Segmentation, n: int) -> np.ndarray:
    """Per-point segment labels ``(n,) int64``: 0 table, k ≥ 1 cluster k (largest first), -1 neither.

    A table inlier that DBSCAN also clustered (an object's foot within ``table_threshold``
    of the plane) is labelled with its cluster: it is part of the object.
    """
    labels = np.full(n, -1, dtype=np.int64)
    labels[scene.table_mask] = 0
    for k, cluster in enumerate(scene.clusters, start=1):
        labels[cluster] = k
    return labels


def describe_segmentation(points: np.ndarray, viewpoint: np.ndarray, seed: int = 0) -> dict:
    """The segmentation of a scene as the ``POST /v1/scenes/segment`` answer.

    Parameters
    ----------
    points : (n, 3) float, metres, any frame
    viewpoint : (3,) float, metres, same frame
    seed : int
        RANSAC seed; 0 is what classify and retrieve use, so the answer is their segmentation.

    Returns
    -------
    dict
        ``labels`` (n,) int (:func:`segment_labels`), ``table`` {normal (3,), offset m},
        ``clusters`` [{points, centroid (3,) m}], largest first.
    """
    points, viewpoint = check_cloud(points, viewpoint)
    scene = segment_scene(points, viewpoint, seed)
    return {
        "labels": segment_labels(scene, len(points)),
        "table": {"normal": scene.table.normal, "offset": scene.table.offset},
        "clusters": [{"points": len(c), "centroid": points[c].mean(axis=0)} for c in scene.clusters],
    }
