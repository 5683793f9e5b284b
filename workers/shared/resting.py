"""Where an object rests on a table: its natural pose, then the most probable dropped ones.

Quasi-static toppling over the convex hull from the centre of mass (trimesh's
``compute_stable_poses``, which needs networkx), each pose placed with its lowest vertex on the
table plane z = 0 (table frame, metres). The store's views and the recognition hypotheses use
the same poses. The drop model and its decimation: docs/methods/shared.md § Resting poses.
"""
from __future__ import annotations

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial import ConvexHull, QhullError

from models_store.errors import InputError


def stable_poses(
    mesh: trimesh.Trimesh,
    n_max: int,
    rng: np.random.Generator,
    *,
    max_hull_faces: int = 200,
    n_samples: int = 1,
    com_sigma: float = 0.0,
) -> list[tuple[np.ndarray, float]]:
    """The resting poses of an object on a table: its natural pose, then the most probable dropped ones.

    *Natural pose*: the catalog models objects as people put them down (bottles, jugs and pans
    standing, tools lying flat); where that pose is statically stable — the centre of mass
    above the interior of the support polygon (:func:`natural_pose_is_stable`) — it comes first.
    A drop model alone puts tall vessels on their side (a 25 cm jug lies in both of its two most
    probable drops), which is not how a robot finds them on a table.

    *Dropped poses*: quasi-static toppling over the convex hull from the centre of mass (uniform density,
    trimesh's ``compute_stable_poses``): each hull face is reached with the probability of
    the solid angle it subtends from the centre of mass, then topples to a stable face. Every
    pose is placed with the object's lowest vertex on the table plane z = 0, the centre of mass
    (the vertex centroid for a non-volume mesh) above the origin, and a random yaw about +z.

    Simplification: the toppling runs on the convex hull decimated to ``max_hull_faces``
    (quadric decimation, which keeps planar facets exact) because trimesh's topple graph is
    pure Python and slow on a finely tessellated curved hull (docs/methods/shared.md § Resting
    poses); on curved parts the resting orientation is then within one decimated facet of
    the true one. The placement (lowest point, centre) uses the full mesh.

    If the mesh is not a closed volume, its hull is degenerate or the centre of mass is not
    strictly inside the hull, the identity orientation is returned (placed and yawed the same
    way) with probability 1.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Object mesh, object frame, metres.
    n_max : int
        At most this many poses, the most probable first.
    rng : np.random.Generator
        Source of the yaw angles and of trimesh's seed; same state -> same poses.
    max_hull_faces : int
        Decimation target of the convex hull used for toppling.
    n_samples, com_sigma : int, float
        Centre-of-mass samples and their isotropic variance (m²) passed to trimesh, to
        average the probabilities over an uncertain centre of mass (default: the exact one).

    Returns
    -------
    list of (T_table_object (4, 4) float, probability float)
        The natural pose first when it is stable, then the dropped poses by descending
        probability. Each probability is the drop model's for that resting orientation (the
        natural pose's: of the dropped pose it coincides with, 0 if none does), renormalised
        over the returned poses where they sum to more than 0.
    """
    if n_max < 1:
        raise InputError("n_max", f"must be >= 1, got {n_max}")
    seed = int(rng.integers(2**32))
    rotations, probs = _resting_rotations(mesh, seed, max_hull_faces, n_samples, com_sigma)
    if natural_pose_is_stable(mesh):
        upright = rotations[:, 2, 2] > np.cos(np.deg2rad(_SAME_POSE_DEG))  # the object's +z still up
        natural_p = probs[upright].sum()
        rotations = np.concatenate([np.eye(3)[None], rotations[~upright]])
        probs = np.concatenate([[natural_p], probs[~upright]])
    rotations, probs = rotations[:n_max], probs[:n_max]
    probs = probs / probs.sum() if probs.sum() > 0 else probs
    centre = mesh.center_mass if mesh.is_volume else mesh.vertices.mean(axis=0)
    yaws = rng.uniform(0.0, 2.0 * np.pi, size=len(probs))
    return [
        (_place_on_table(mesh.vertices, centre, _yaw(a) @ R), float(p))
        for R, a, p in zip(rotations, yaws, probs)
    ]


#: Dropped orientations whose up axis is within this of the natural pose's are that pose (degrees).
_SAME_POSE_DEG = 5.0


#: Vertices this close to the lowest one carry the object in its natural pose (metres).
_SUPPORT_TOLERANCE = 0.001


def natural_pose_is_stable(mesh: trimesh.Trimesh, margin: float = 0.002) -> bool:
    """Whether a mesh rests stably in its own frame's pose (object frame: ``z = 0`` is its lowest point).

    Stable iff the centre of mass (uniform density) projects at least ``margin`` (metres) inside
    the convex hull of the support points, the vertices within 1 mm of the lowest one.
    """
    if not mesh.is_volume:
        return False
    v = np.asarray(mesh.vertices)
    support = v[v[:, 2] <= v[:, 2].min() + _SUPPORT_TOLERANCE][:, :2]
    if len(support) < 3:
        return False
    try:
        hull = ConvexHull(support)
    except QhullError:
        return False
    com = np.asarray(mesh.center_mass)[:2]
    # hull.equations rows [n, c]: n · p + c <= 0 inside, n unit
    return bool(np.all(hull.equations[:, :2] @ com + hull.equations[:, 2] <= -margin))


def _resting_rotations(
    mesh: trimesh.Trimesh, seed: int, max_hull_faces: int, n_samples: int, com_sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(k, 3, 3)`` of the stable poses and their probabilities ``(k,)``, sorted."""
    fallback = np.eye(3)[None], np.ones(1)
    if not mesh.is_volume:
        return fallback
    try:
        hull = _decimated_hull(mesh, max_hull_faces)
    except QhullError:
        return fallback
    com = mesh.center_mass
    # trimesh resamples the centre of mass until it falls inside the hull: it would never
    # return for one outside (or on) it.
    if not np.all(np.einsum("ij,ij->i", com - hull.triangles_center, hull.face_normals) < 0):
        return fallback
    transforms, probs = trimesh.poses.compute_stable_poses(
        hull, center_mass=com, sigma=com_sigma, n_samples=n_samples, seed=seed
    )
    if len(probs) == 0:
        return fallback
    return np.asarray(transforms)[:, :3, :3], np.asarray(probs, dtype=np.float64)


def _decimated_hull(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """Convex hull of ``mesh``, quadric-decimated to at most ``max_faces`` triangles."""
    hull = mesh.convex_hull
    if len(hull.faces) <= max_faces:
        return hull
    o3d_hull = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(hull.vertices), o3d.utility.Vector3iVector(hull.faces)
    )
    small = o3d_hull.simplify_quadric_decimation(max_faces)
    return trimesh.Trimesh(np.asarray(small.vertices), np.asarray(small.triangles)).convex_hull


def _yaw(angle: float) -> np.ndarray:
    """Rotation about +z by ``angle`` (rad), ``(3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _place_on_table(vertices: np.ndarray, centre: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``T_table_object`` rotating by ``R``, lowest vertex on z = 0, ``centre`` above the origin."""
    z_min = (vertices @ R[2]).min()
    c = R @ centre
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (-c[0], -c[1], -z_min)
    return T

