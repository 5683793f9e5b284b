"""Point-cloud preprocessing shared by the store build and the online path: normals.

Normals are estimated from the observed cloud itself (never from a mesh), so the store's
templates see the same noise the service sees on a robot's cloud.
"""
from __future__ import annotations

import numpy as np
import open3d as o3d


def estimate_normals(
    points: np.ndarray, viewpoint: np.ndarray, *, radius: float = 0.012, max_nn: int = 30
) -> np.ndarray:
    """Surface normals oriented towards the viewpoint ([Bohg16] §V-A: normals per point).

    Parameters
    ----------
    points : (n, 3) float, metres
        Observed cloud.
    viewpoint : (3,) float, metres
        Sensor centre, same frame.
    radius : float, metres
        Neighbourhood radius of the local plane fit (open3d hybrid search).
    max_nn : int
        Neighbour cap of that fit.

    Returns
    -------
    (n, 3) float
        Unit normals with ``dot(n, viewpoint - p) >= 0``.
    """
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    normals = np.asarray(pcd.normals)
    flip = np.einsum("ij,ij->i", normals, np.asarray(viewpoint) - points) < 0
    normals[flip] *= -1.0
    return normals
