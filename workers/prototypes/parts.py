"""Part candidates: the object surface near a grasp, cut by box regions of interest ([Detry13] §III-B).

Each grasp example's object mesh is sampled uniformly (one point per ``spacing²`` m² of surface,
seeded), expressed in the example's hand frame at closing (metres), and cut by three box ROIs per
preshape into parts of growing size (*small*, *medium*, *long*; fixed boxes in the hand frame
derived from the gripper, :func:`default_rois`, recorded in the store manifest). A part keeps at
most ``max_points`` points and is dropped with fewer than ``min_points``.

Simplification, named: the two preshapes (top, side) share one set of ROI boxes. The boxes and why:
docs/methods/prototypes.md § Part candidates.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from workers.shared.geometry import invert, transform_points
from workers.shared.gripper import Gripper

ROI_NAMES = ("small", "medium", "long")


@dataclass(frozen=True)
class PartParams:
    """Sampling of part candidates (stored in the manifest).

    Attributes
    ----------
    spacing : float, metres
        Mean distance between surface samples (one per spacing² of area).
    max_points, min_points : int
        Point budget of a part, and the fewest that make a part.
    """

    spacing: float = 0.005
    max_points: int = 600
    min_points: int = 30

    def to_dict(self) -> dict:
        return asdict(self)


def default_rois(gripper: Gripper) -> np.ndarray:
    """The three ROI boxes (docs/methods/prototypes.md § Part candidates), ``(3, 2, 3)`` float, metres, hand frame.

    ``[roi, (min corner, max corner), xyz]`` in :data:`ROI_NAMES` order.
    """
    half_x = gripper.max_aperture / 2 + gripper.finger_thickness
    w, L = gripper.finger_width, gripper.finger_length
    return np.array([[[-half_x, -k * w, -L / 2], [half_x, k * w, z_max]]
                     for k, z_max in ((1, L / 2), (2, L), (4, 1.5 * L))])


def in_box(points: np.ndarray, box: np.ndarray) -> np.ndarray:
    """``(..., n)`` bool: ``points (..., n, 3)`` inside the axis-aligned ``box (2, 3)``."""
    return ((points >= box[0]) & (points <= box[1])).all(axis=-1)


def sample_surface(mesh: trimesh.Trimesh, spacing: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform surface samples of ``mesh`` at ``spacing`` and their outward face normals.

    Returns
    -------
    points, normals : (n, 3) float, the mesh's frame
    """
    count = max(int(np.ceil(mesh.area / spacing**2)), 1)
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=int(rng.integers(2**31)))
    return np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[faces], dtype=np.float64)


@dataclass(frozen=True)
class Part:
    """One part candidate.

    Attributes
    ----------
    example : int
        Index of its grasp example.
    roi : int
        Index into :data:`ROI_NAMES`.
    points, normals : (n, 3) float, metres, hand frame at closing
    """

    example: int
    roi: int
    points: np.ndarray
    normals: np.ndarray


def cut_parts(example: int, points_object: np.ndarray, normals_object: np.ndarray, T_object_hand: np.ndarray,
              rois: np.ndarray, params: PartParams, rng: np.random.Generator) -> list[Part]:
    """The parts of one example: its object's surface samples inside each ROI, hand frame.

    Parameters
    ----------
    points_object, normals_object : (m, 3) float, object frame (:func:`sample_surface`)
    T_object_hand : (4, 4) float
    rois : (r, 2, 3) float, hand frame
    """
    T_hand_object = invert(T_object_hand)
    points = transform_points(T_hand_object, points_object)
    normals = normals_object @ T_hand_object[:3, :3].T
    out = []
    for r, box in enumerate(rois):
        inside = np.flatnonzero(in_box(points, box))
        if len(inside) < params.min_points:
            continue
        if len(inside) > params.max_points:
            inside = np.sort(rng.choice(inside, size=params.max_points, replace=False))
        out.append(Part(example, r, points[inside], normals[inside]))
    return out
