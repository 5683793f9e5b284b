"""The cluster representation: grasps planned and scored on the observed point cluster alone.

[Brook11] §IV-D's cluster planner (its reference [12], Hsiao et al. 2010) for the store's
parallel-jaw hand, in the table frame (:mod:`workers.fusion.observation`), metres.
:func:`propose`: *top* and *side* grasps on the cluster's table-aligned bounding box (horizontal
axes the footprint's principal axes), each lifted clear of the table by ``table_clearance``.
:func:`raw_scores`, for any hand pose: 0 if the open hand is under the table or holds
``COLLISION_POINTS`` points in a finger or the palm, else aperture fit × points in the hand ×
box alignment × centring, a heuristic in [0, 1] that :mod:`workers.fusion.calibration` maps to a
success probability. Each factor: docs/methods/fusion.md § The cluster planner.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workers.shared.geometry import compose
from workers.shared.gripper import Gripper

TOP_DEPTHS = (0.01, 0.02, 0.035)
SIDE_DEPTHS = (0.015, 0.0225)
SIDE_BELOW_TOP = 0.02
FIT_START = 0.7
POINTS_REF = 0.1
#: Observed points inside a finger or the palm that make the open hand collide (one is noise).
COLLISION_POINTS = 2
#: Cluster points the raw score looks at (a fixed-seed subsample; the score is a count ratio).
MAX_SCORE_POINTS = 250


@dataclass(frozen=True)
class Box:
    """Table-aligned bounding box of a cluster.

    Attributes
    ----------
    centre : (3,) float, metres, table frame — centre of the box (z = half its height)
    axes : (3, 3) float — columns: major footprint axis, minor footprint axis, +z
    extents : (3,) float, metres — full side lengths along ``axes``
    """

    centre: np.ndarray
    axes: np.ndarray
    extents: np.ndarray


def bounding_box(cluster: np.ndarray) -> Box:
    """The box of the module text for ``cluster (k, 3)`` (table frame, z up)."""
    xy = cluster[:, :2]
    mean = xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy - mean, full_matrices=False)
    u = np.array([vt[0, 0], vt[0, 1], 0.0])
    axes = np.column_stack([u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]])
    local = cluster @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    lo[2] = 0.0
    return Box(centre=axes @ ((lo + hi) / 2), axes=axes, extents=hi - lo)


def lift_above_table(poses: np.ndarray, gripper: Gripper, clearance: float) -> np.ndarray:
    """``poses (m, 4, 4)`` raised along table +z until every hand box corner is at ``clearance`` or above."""
    corners = _box_corners(gripper)
    z = np.einsum("kj,mj->mk", corners, poses[:, 2, :3]) + poses[:, 2, 3:4]
    out = poses.copy()
    out[:, 2, 3] += np.maximum(clearance - z.min(axis=1), 0.0)
    return out


def propose(cluster: np.ndarray, gripper: Gripper, clearance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Bounding-box-aligned candidate hand poses at closing (module text).

    Returns
    -------
    poses : (m, 4, 4) float, table frame
    depth : (m,) float, metres — planned TCP depth behind the box face the hand approaches
    """
    box = bounding_box(cluster)
    down = np.array([0.0, 0.0, -1.0])
    top = box.extents[2]
    poses, depths = [], []
    for close, along in ((0, 1), (1, 0)):
        x = box.axes[:, close]
        R = np.column_stack([x, np.cross(down, x), down])
        half = box.extents[along] / 2
        for offset in (0.0, -half / 1.5, half / 1.5) if half > gripper.finger_width else (0.0,):
            for depth in TOP_DEPTHS:
                t = box.centre + offset * box.axes[:, along]
                poses.append(compose(R, np.array([t[0], t[1], top - depth])))
                depths.append(depth)
    for approach_axis, close_axis in ((0, 1), (1, 0)):
        for sign in (1.0, -1.0):
            z = sign * box.axes[:, approach_axis]
            x = box.axes[:, close_axis]
            R = np.column_stack([x, np.cross(z, x), z])
            near = box.centre - z * box.extents[approach_axis] / 2
            for depth in SIDE_DEPTHS:
                reach = min(depth, box.extents[approach_axis] / 2)
                for height in {top / 2, max(top - SIDE_BELOW_TOP, top / 2)}:
                    t = near + reach * z
                    poses.append(compose(R, np.array([t[0], t[1], height])))
                    depths.append(reach)
    return lift_above_table(np.stack(poses), gripper, clearance), np.asarray(depths)


def score_points(cluster: np.ndarray, seed: int = 0) -> np.ndarray:
    """The fixed-seed subsample of at most :data:`MAX_SCORE_POINTS` points :func:`raw_scores` uses."""
    if len(cluster) <= MAX_SCORE_POINTS:
        return cluster
    return cluster[np.random.default_rng(seed).choice(len(cluster), MAX_SCORE_POINTS, replace=False)]


def raw_scores(poses: np.ndarray, points: np.ndarray, box: Box, gripper: Gripper,
               clearance: float = 0.0) -> np.ndarray:
    """The heuristic raw score of each hand pose on the observed cluster (module text).

    Parameters
    ----------
    poses : (m, 4, 4) float — hand frames at closing, table frame
    points : (k, 3) float, metres, table frame — cluster points (:func:`score_points`)
    box : Box — the cluster's :func:`bounding_box`
    gripper : Gripper
    clearance : float, metres — lowest allowed hand height above the table

    Returns
    -------
    (m,) float in [0, 1]
    """
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    local = (points[None] - t[:, None]) @ R  # (m, k, 3) hand frame (stacked matmul: faster than einsum here)
    a, half_w, half_l = gripper.max_aperture, gripper.finger_width / 2, gripper.finger_length / 2
    x, y, z = local[..., 0], local[..., 1], local[..., 2]
    between = (np.abs(x) <= a / 2) & (np.abs(y) <= half_w) & (np.abs(z) <= half_l)
    boxes = gripper.boxes()
    inside_hand = np.zeros(between.shape, dtype=bool)
    for lo, hi in boxes:
        inside_hand |= ((local >= lo) & (local <= hi)).all(axis=-1)
    corners = _box_corners(gripper)
    corner_z = np.einsum("kj,mj->mk", corners, poses[:, 2, :3]) + poses[:, 2, 3:4]
    feasible = (corner_z.min(axis=1) >= clearance - 1e-9) & (inside_hand.sum(axis=1) < COLLISION_POINTS)
    n_in = between.sum(axis=1)
    span = np.where(n_in > 0, np.where(between, x, -np.inf).max(axis=1) - np.where(between, x, np.inf).min(axis=1), a)
    centre = np.where(between, x, 0.0).sum(axis=1) / np.maximum(n_in, 1)
    fit = np.clip((a - span) / ((1.0 - FIT_START) * a), 0.0, 1.0)
    fill = np.minimum(1.0, n_in / max(POINTS_REF * len(points), 1.0))
    align = np.abs(R[:, :, 0] @ box.axes).max(axis=1) * np.abs(R[:, :, 2] @ box.axes).max(axis=1)
    centring = np.clip(1.0 - np.abs(centre) / (a / 2), 0.0, 1.0)
    return np.where(feasible, fit * fill * align * centring, 0.0)


def _box_corners(gripper: Gripper) -> np.ndarray:
    """(24, 3) hand-frame corners of the open hand's three boxes."""
    boxes = gripper.boxes()
    pick = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
    return np.concatenate([box[pick, np.arange(3)] for box in boxes])

