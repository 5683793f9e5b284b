"""Rigid transforms, quaternions and grasp frames over numpy arrays.

Conventions (docs/methods/shared.md § Conventions): metres and radians; quaternions ``[x, y, z, w]`` (ROS order);
poses inside as 4x4 homogeneous matrices. Functions are vectorised over a leading axis.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from workers.jit import serial_kernel


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a rigid transform.

    Parameters
    ----------
    T : (4, 4) float
        Homogeneous transform ``T_a_b`` (points in frame b to frame a).
    points : (n, 3) float
        Points in frame b.

    Returns
    -------
    (n, 3) float
        Points in frame a.
    """
    return points @ T[:3, :3].T + T[:3, 3]


@serial_kernel
def _in_frame(points: np.ndarray, R: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Kernel of :func:`in_frame`."""
    out = np.empty((points.shape[0], 3))
    for i in range(points.shape[0]):
        a, b, c = points[i, 0] - origin[0], points[i, 1] - origin[1], points[i, 2] - origin[2]
        for j in range(3):
            out[i, j] = a * R[0, j] + b * R[1, j] + c * R[2, j]
    return out


def in_frame(points: np.ndarray, R: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """``(points - origin) @ R``, ``(n, 3)``: coordinates of ``points (n, 3)`` in the frame whose
    axes are the columns of ``R (3, 3)`` and whose origin is ``origin (3,)``.

    One compiled pass: numpy's ``(n, 3) @ (3, 3)`` goes through a BLAS call many times slower on
    large clouds (and erratic on a loaded machine, its threads spinning).
    """
    return _in_frame(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(R, dtype=np.float64),
                     np.ascontiguousarray(origin, dtype=np.float64))


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, ``(..., 4, 4) -> (..., 4, 4)``."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def compose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack rotations ``(..., 3, 3)`` and translations ``(..., 3)`` into ``(..., 4, 4)``."""
    out = np.zeros(R.shape[:-2] + (4, 4), dtype=np.float64)
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def pose_to_matrix(position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """``position (..., 3)`` + quaternion ``(..., 4)`` xyzw -> ``(..., 4, 4)``."""
    position = np.asarray(position, dtype=np.float64)
    q = np.asarray(orientation, dtype=np.float64)
    R = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(q.shape[:-1] + (3, 3))
    return compose(R, position)


def matrix_quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` xyzw, w >= 0, of rotation matrices ``(..., 3, 3)``.

    Shepperd's method, vectorised: per matrix the largest of 4w², 4x², 4y², 4z² (from the trace
    and the diagonal) fixes the component the others are divided by, so no division is
    ill-conditioned. For the orthonormal matrices of rigid transforms it equals scipy's
    ``Rotation.from_matrix(R).as_quat()`` (up to sign, to rounding) at a small fraction of the
    cost: scipy first projects every matrix onto the rotations by a singular value
    decomposition, which was the largest single cost of a collaborative plan's regression.
    """
    R = np.asarray(R, dtype=np.float64)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    four_sq = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], axis=1)
    k = np.argmax(four_sq, axis=1)
    s = 2.0 * np.sqrt(np.maximum(four_sq[np.arange(len(R)), k], 1e-300))  # 4 × the largest component
    xy, xz, yz = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    wx, wy, wz = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    options = np.stack([
        np.stack([s * s / 4, xy, xz, wx], axis=1),  # x largest
        np.stack([xy, s * s / 4, yz, wy], axis=1),  # y largest
        np.stack([xz, yz, s * s / 4, wz], axis=1),  # z largest
        np.stack([wx, wy, wz, s * s / 4], axis=1),  # w largest
    ], axis=1) / s[:, None, None]
    q = options[np.arange(len(R)), k]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(shape + (4,))


def matrix_to_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(..., 4, 4)`` -> (position ``(..., 3)``, quaternion ``(..., 4)`` xyzw, w >= 0)."""
    T = np.asarray(T, dtype=np.float64)
    return T[..., :3, 3].copy(), matrix_quaternions(T[..., :3, :3])


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Unit vectors along ``axis``; zero vectors stay zero."""
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def frames_from_normals(normals: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Base template frames for outward surface normals ([Bohg16] §IV-A).

    Parameters
    ----------
    normals : (n, 3) float
        Outward unit normals (pointing to the viewer side).
    up : (3,) float, optional
        Reference direction fixing the x axis at roll 0 (default: table +z, or +x where the
        normal is near-parallel to it). Any fixed choice works: the 8 rolls cover the circle.

    Returns
    -------
    (n, 3, 3) float
        Rotation matrices whose columns are x (closing), y, z = -normal (approach).
    """
    z = -normalize(np.asarray(normals, dtype=np.float64))
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    ref = np.broadcast_to(up, z.shape).copy()
    parallel = np.abs(z @ up) > 0.95
    ref[parallel] = np.array([1.0, 0.0, 0.0])
    x = normalize(np.cross(ref, z))
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def roll_matrices(n_rolls: int) -> np.ndarray:
    """Rotations about +z by ``j * 2π / n_rolls``, ``(n_rolls, 3, 3)``."""
    a = 2.0 * np.pi * np.arange(n_rolls) / n_rolls
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((n_rolls, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def grasp_poses(
    origins: np.ndarray, frames: np.ndarray, standoffs: np.ndarray, n_rolls: int = 8
) -> np.ndarray:
    """Hand poses for every template origin × roll × stand-off (docs/methods/shared.md § Conventions).

    Parameters
    ----------
    origins : (n, 3) float, metres
        Template origins on the observed surface.
    frames : (n, 3, 3) float
        Base template frames (columns x, y, z = approach), from :func:`frames_from_normals`.
    standoffs : (s,) float, metres
        TCP depths behind the template origin along +z.
    n_rolls : int
        Rolls about +z, ``2π / n_rolls`` apart.

    Returns
    -------
    (n, n_rolls, s, 4, 4) float
        Hand frame at closing (TCP at ``origin + standoff * z``, axes of the rolled template).
    """
    R = np.einsum("nij,rjk->nrik", frames, roll_matrices(n_rolls))
    z = R[..., :, 2]  # (n, r, 3)
    t = origins[:, None, None, :] + np.asarray(standoffs)[None, None, :, None] * z[:, :, None, :]
    Rb = np.broadcast_to(R[:, :, None], t.shape[:-1] + (3, 3))
    return compose(Rb, t)


def random_rotations_small(n: int, sigma_rad: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations with axis-angle vectors ~ N(0, σ² I), ``(n, 3, 3)``."""
    return Rotation.from_rotvec(rng.normal(0.0, sigma_rad, size=(n, 3))).as_matrix()
