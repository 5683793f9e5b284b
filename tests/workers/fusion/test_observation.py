"""The observation: one point per voxel for segmentation, the object back at full resolution."""
from __future__ import annotations

import numpy as np

from tests.scenes import box_view
from workers.fusion.observation import SEGMENTATION, VOXEL, observe, thinned


def test_thinned_keeps_the_first_point_of_every_voxel_and_maps_each_point_to_it():
    points, _ = box_view(size=0.06)
    keep, cell = thinned(points)
    voxel = np.floor(points / VOXEL).astype(np.int64)
    assert len(np.unique(voxel, axis=0)) == len(keep) and np.all(np.diff(keep) > 0)
    np.testing.assert_array_equal(voxel[keep[cell]], voxel)  # the representative shares the point's voxel
    assert np.all(keep[cell] <= np.arange(len(points)))  # and comes first in cloud order


def test_cloud_cluster_is_the_cube_at_full_resolution():
    points, eye = box_view(size=0.06)
    obs = observe(points, eye)
    # the table is z = 0: every point more than min_height up is the cube's, and only those
    on_cube = np.flatnonzero(points[:, 2] > SEGMENTATION.min_height + 1e-4)
    assert set(on_cube) <= set(obs.cloud_cluster)
    assert np.all(points[obs.cloud_cluster, 2] > SEGMENTATION.min_height - 1e-4)
    segmentation = obs.cloud_segmentation()
    assert len(segmentation.clusters) == 1 and segmentation.object_points.tolist() == obs.cloud_cluster.tolist()
    np.testing.assert_array_equal(segmentation.table_mask, np.abs(points[:, 2]) < SEGMENTATION.table_threshold)
