"""One request's observation: the cloud checked once, its table plane, segmentation and
visibility model made once and passed to every method that reads them.

Frames and units are the request's: points ``(n, 3)`` float64 metres, the viewpoint (the
sensor origin) in the same frame. The segmentation is [Bohg16] Fig. 1's table plane (RANSAC)
and object clusters (DBSCAN), :func:`workers.shared.scene.segment_scene`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workers.shared.scene import Plane, SceneParams, Segmentation, check_cloud, fit_table_plane, segment_scene
from workers.shared.visibility import Visibility


@dataclass
class SceneObservation:
    """A checked cloud and what is computed from it on first use (then kept).

    Build it with :meth:`checked`; a caller that has the segmentation already (the planner
    derives it from its own) passes it in.

    Attributes
    ----------
    points : (n, 3) float64, metres, the request's frame
    viewpoint : (3,) float64, metres, same frame
    seed : int — seed of the RANSAC hypotheses
    params : SceneParams — the segmentation's parameters
    """

    points: np.ndarray
    viewpoint: np.ndarray
    seed: int = 0
    params: SceneParams = field(default_factory=SceneParams)
    _segmentation: Segmentation | None = None
    _table: Plane | None = None
    _visibility: Visibility | None = None

    @classmethod
    def checked(cls, points: np.ndarray, viewpoint: np.ndarray, seed: int = 0, params: SceneParams | None = None,
                segmentation: Segmentation | None = None) -> "SceneObservation":
        """The observation of ``points`` seen from ``viewpoint``, or InputError naming the field
        (:func:`workers.shared.scene.check_cloud`)."""
        points, viewpoint = check_cloud(points, viewpoint)
        return cls(points, viewpoint, int(seed), params or SceneParams(), segmentation)

    def segmentation(self) -> Segmentation:
        """Table plane and object clusters (:func:`workers.shared.scene.segment_scene`)."""
        if self._segmentation is None:
            self._segmentation = segment_scene(self.points, self.viewpoint, self.seed, self.params)
        return self._segmentation

    def table(self) -> Plane:
        """The table plane alone: the segmentation's when it is made, else the same RANSAC fit
        (same generator) without clustering the objects."""
        if self._segmentation is not None:
            return self._segmentation.table
        if self._table is None:
            self._table = fit_table_plane(self.points, self.viewpoint, np.random.default_rng(self.seed), self.params)[0]
        return self._table

    def visibility(self) -> Visibility:
        """What the sensor could and could not see from the viewpoint (:class:`Visibility`)."""
        if self._visibility is None:
            self._visibility = Visibility(self.points, self.viewpoint)
        return self._visibility
