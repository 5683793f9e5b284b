"""The guarded approach: where the hand stops above the table (docs/methods/shared.md).

From the pre-grasp straight along the hand's +z towards the closing pose, the hand stops where
any corner of its open boxes would come within ``clearance`` (metres) of the table plane; the
labeller, classify, retrieval and the prototype fit all stop it with :func:`guarded_stop`, so a
served pose is the pose its label is for. The back-off is exact: every corner's height changes
by ``δ · (−z · n)``, so the smallest sufficient one is the largest over the corners.
:attr:`Stop.reachable` is False when the stop leaves the template origin outside the pads
(hand z ∈ [−L/2, +L/2]) or no back-off helps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workers.shared.gripper import Gripper


@dataclass(frozen=True)
class Stop:
    """Where each guarded approach stops.

    Attributes
    ----------
    poses : (G, 4, 4) float
        Hand frames at closing where the hand stops (the input poses moved back along their own
        −z by ``backoff``; unchanged where not reachable).
    depth : (G,) float, metres
        TCP depth behind the template origin at the stop (the planned stand-off minus the back-off).
    backoff : (G,) float, metres
        How much shorter than planned the approach is (0: the planned stand-off was reached;
        inf: no back-off clears the table).
    reachable : (G,) bool
        The stop keeps the template origin within the finger pads.
    """

    poses: np.ndarray
    depth: np.ndarray
    backoff: np.ndarray
    reachable: np.ndarray


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """The corners ``(8 b, 3)`` of axis-aligned boxes ``(b, 2, 3)`` (min and max corner each)."""
    pick = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T  # (8, 3) lo/hi choice
    return np.concatenate([box[pick, np.arange(3)] for box in np.asarray(boxes)])


def table_backoff(poses: np.ndarray, gripper: Gripper, normal: np.ndarray, offset: float,
                  clearance: float) -> np.ndarray:
    """Smallest retreat along each hand's −z that keeps the open hand ``clearance`` above a plane.

    Parameters
    ----------
    poses : (G, 4, 4) float
        Hand frames at closing, the plane's frame.
    gripper : Gripper
    normal : (3,) float
        Unit normal of the table plane ``normal · p + offset = 0``, pointing to the free side.
    offset : float, metres
    clearance : float, metres
        Height above the plane every corner of the open hand must keep.

    Returns
    -------
    (G,) float, metres
        ``δ >= 0``; ``inf`` where a corner is too low and the approach does not descend
        towards the plane (no retreat lifts it).
    """
    poses = np.asarray(poses, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    corners = box_corners(gripper.boxes())  # the open hand: two fingers and the palm
    height = np.einsum("gij,cj->gci", poses[:, :3, :3], corners) @ normal + (poses[:, :3, 3] @ normal + offset)[:, None]
    deficit = (clearance - height).max(axis=1)  # (G,) how far the lowest corner is below the clearance
    descent = -(poses[:, :3, 2] @ normal)  # height lost per metre of approach
    with np.errstate(divide="ignore", invalid="ignore"):
        backoff = np.where(deficit <= 0, 0.0, np.where(descent > 1e-9, deficit / descent, np.inf))
    return backoff


def retreat(poses: np.ndarray, backoff: np.ndarray) -> np.ndarray:
    """Poses ``(G, 4, 4)`` moved back along their own −z by ``backoff (G,)`` metres (unchanged where it is inf)."""
    moved = np.array(poses, dtype=np.float64)
    moved[:, :3, 3] -= np.where(np.isfinite(backoff), backoff, 0.0)[:, None] * moved[:, :3, 2]
    return moved


def guarded_stop(poses: np.ndarray, standoff: np.ndarray, gripper: Gripper, normal: np.ndarray, offset: float,
                 clearance: float) -> Stop:
    """The guarded approach of planned grasps against a table plane (module docstring).

    Parameters
    ----------
    poses : (G, 4, 4) float
        Planned hand frames at closing (TCP ``standoff`` behind the template origin), the
        plane's frame.
    standoff : float or (G,) float, metres
        Planned TCP depth behind the template origin.
    gripper : Gripper
    normal : (3,) float
        Unit table normal, towards the free side.
    offset : float, metres
        Plane offset: ``normal · p + offset`` is a point's height above the table.
    clearance : float, metres
        ``table_clearance`` of the store.

    Returns
    -------
    Stop
    """
    poses = np.asarray(poses, dtype=np.float64)
    standoff = np.broadcast_to(np.asarray(standoff, dtype=np.float64), (len(poses),))
    backoff = table_backoff(poses, gripper, normal, offset, clearance)
    depth = standoff - backoff
    reachable = np.isfinite(backoff) & (depth >= -gripper.finger_length / 2)
    return Stop(poses=retreat(poses, backoff), depth=np.where(np.isfinite(backoff), depth, -np.inf), backoff=backoff,
                reachable=reachable)
