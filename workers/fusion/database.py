"""The store's precomputed grasps of every model, as the regression of [Brook11] §III needs them.

[Brook11] §IV-B: "an average of 539 grasps for each model", computed off-line in GraspIt!.
Here G_r is every labelled grasp of the store object (templates × rolls × stand-offs, object
frame) with its robust success probability from the labeller as C(s|g_r, r). A grasp's label
depends on the resting pose it was labelled in (the table is an obstacle), so G_r of a
hypothesis is the model's grasps labelled in the resting pose the hypothesis was matched in.
Simplification, named: for a resting pose the store did not render, G_r is all the model's
grasps, whose labels then include the table of another resting pose.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models_store.store import Store
from workers.fusion.regression import GraspRegressor


@dataclass
class ModelGrasps:
    """One model's grasps, object frame.

    Attributes
    ----------
    poses : (G, 4, 4) float — hand frames at closing
    quality : (G,) float — labeller success probability
    pose_index : (G,) int — resting pose (store pose index) it was labelled in
    depth : (G,) float, metres — stand-off of the grasp
    """

    poses: np.ndarray
    quality: np.ndarray
    pose_index: np.ndarray
    depth: np.ndarray
    _regressors: dict = field(default_factory=dict, repr=False)

    def rows(self, pose_index: int) -> np.ndarray:
        """Grasp rows labelled in resting pose ``pose_index``; every row for −1 (a pose the store did not render)."""
        return np.flatnonzero(self.pose_index == pose_index) if pose_index >= 0 else np.arange(len(self.quality))

    def regressor(self, pose_index: int) -> GraspRegressor:
        """eq. 2–3 over the grasps of one resting pose (built once)."""
        if pose_index not in self._regressors:
            rows = self.rows(pose_index)
            self._regressors[pose_index] = GraspRegressor(self.poses[rows], self.quality[rows])
        return self._regressors[pose_index]


def load_grasps(store: Store, object_id: str) -> ModelGrasps:
    """The labelled grasps of ``object_id`` (flattened templates × rolls × stand-offs)."""
    matrix = np.asarray(store.object_array(object_id, "grasp_matrix"), dtype=np.float64)
    p, r, s = matrix.shape[:3]
    view_pose = np.asarray(store.object_array(object_id, "view_pose_index"))
    template_pose = view_pose[np.asarray(store.object_array(object_id, "template_view"))]
    standoffs = np.asarray(store.manifest["standoffs"], dtype=np.float64)
    return ModelGrasps(
        poses=matrix.reshape(-1, 4, 4),
        quality=np.asarray(store.object_array(object_id, "grasp_probability"), dtype=np.float64).reshape(-1),
        pose_index=np.repeat(template_pose, r * s).astype(np.int64),
        depth=np.tile(standoffs, p * r),
    )
