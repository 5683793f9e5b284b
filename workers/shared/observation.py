"""One request's observation: the cloud checked once, its table plane, segmentation and
visibility model made once and passed to every method that reads them.

Frames and units are the request's: points ``(n, 3)`` float64 metres, the viewpoint (the
sensor origin) in the same frame. The segmentation is [Bohg16] Fig. 1's table plane (RANSAC)
and object clusters (DBSCAN), :func:`workers.shared.scene.segment_scene`, fitted on the cloud
thinned to the method's resolution; the visibility model may be asked for a region only (the
templates' reach around their origins): then its z-buffer is the window that sees it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from workers.shared.scene import Plane, SceneParams, Segmentation, check_cloud, fit_table_plane, segment_scene
from workers.shared.visibility import WINDOW_MARGIN, Visibility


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
    _visibility_box: np.ndarray | None = None
    _tree: cKDTree | None = None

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

    def tree(self) -> cKDTree:
        """A k-d tree over ``points`` (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def visibility(self, around: np.ndarray | None = None, reach: float = 0.0) -> Visibility:
        """What the sensor could and could not see from the viewpoint (:class:`Visibility`).

        Parameters
        ----------
        around : (k, 3) float, metres, optional
            Points the caller queries within ``reach`` of: the model's z-buffer is then only the
            window of the whole cloud's that sees their box (grown by ``WINDOW_MARGIN``; the
            same answers there, :class:`workers.shared.visibility.Visibility`); default the
            whole image. A model made for a box holding this one (or for all) is reused.
        reach : float, metres
        """
        box = None if around is None else np.stack([around.min(axis=0) - reach - WINDOW_MARGIN,
                                                    around.max(axis=0) + reach + WINDOW_MARGIN])
        made = self._visibility_box
        if self._visibility is not None and (made is None or (box is not None and (made[0] <= box[0]).all()
                                                               and (box[1] <= made[1]).all())):
            return self._visibility
        self._visibility, self._visibility_box = Visibility(self.points, self.viewpoint, box), box
        return self._visibility
