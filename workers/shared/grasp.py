"""The grasp every answer returns: what a parallel-jaw robot executes and can threshold.

One type for classify, retrieve, prototypes and plan: the hand pose at closing (where the
guarded approach stops), the pre-grasp backed off along its −z, the jaw opening and the
score, plus the fields a method adds (``extras``). Poses on the wire are ``{"position":
[x, y, z], "orientation": [x, y, z, w]}`` (ROS order), metres, in the request's frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workers.shared.geometry import matrix_to_pose
from workers.shared.gripper import Gripper

#: The fields every answer's grasp has; the API's grasp schemas are checked against them.
GRASP_FIELDS: tuple[str, ...] = ("pose", "pregrasp", "width", "score")


def pose_doc(T: np.ndarray) -> dict:
    """A 4×4 pose as ``{"position": [x, y, z], "orientation": [x, y, z, w]}``."""
    position, orientation = matrix_to_pose(T)
    return {"position": position.tolist(), "orientation": orientation.tolist()}


@dataclass(frozen=True)
class AnswerGrasp:
    """One grasp of an answer.

    Parameters
    ----------
    pose : (4, 4) float
        Hand frame at closing (TCP; +z approach, +x closing), metres, the request's frame.
    depth : float
        TCP depth behind the surface point the grasp aims at, metres: how far the pre-grasp
        backs off (``Gripper.pregrasp``).
    score : float
        What the robot thresholds (each method says what it is).
    extras : dict
        The method's own fields (JSON-ready), after the common ones.
    """

    pose: np.ndarray
    depth: float
    score: float
    extras: dict = field(default_factory=dict)

    def doc(self, gripper: Gripper) -> dict:
        """The wire form: :data:`GRASP_FIELDS` then ``extras``."""
        return {
            "pose": pose_doc(self.pose),
            "pregrasp": pose_doc(gripper.pregrasp(self.pose, self.depth)),
            "width": gripper.max_aperture,
            "score": float(self.score),
            **self.extras,
        }
