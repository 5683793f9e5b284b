"""Table plane by RANSAC and objects by DBSCAN on known scenes; bad scenes name their field."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.errors import InputError
from tests.scenes import box_view
from workers.shared.scene import SceneParams, check_cloud, describe_segmentation, segment_scene, viewpoint_inside


@pytest.fixture(scope="module")
def view():
    return box_view(size=0.06)


def test_box_on_table_gives_the_z0_table_and_one_cluster_of_the_box(view):
    points, eye = view
    scene = segment_scene(*check_cloud(points, eye))
    assert np.allclose(scene.table.normal, [0, 0, 1], atol=1e-3)
    assert abs(scene.table.offset) < 1e-4  # the plane z = 0
    assert len(scene.clusters) == 1
    box = np.flatnonzero(points[:, 2] > SceneParams().min_height)
    assert np.array_equal(scene.clusters[0], box)
    assert scene.table_mask.sum() == (np.abs(points[:, 2]) < SceneParams().table_threshold).sum()


def test_two_boxes_are_two_clusters_largest_first(view):
    points, eye = view
    near = points[points[:, 2] > 0.008] + [0.0, 0.2, 0.0]  # a copy of the box 20 cm to the side
    cloud = np.concatenate([points, near[::2]])
    scene = segment_scene(*check_cloud(cloud, eye))
    assert [len(c) for c in scene.clusters] == [len(near), len(near[::2])]
    assert scene.clusters[1].min() >= len(points)  # the second cluster is the copy


def test_all_points_on_the_table_is_an_input_error_on_cloud(view):
    points, eye = view
    with pytest.raises(InputError) as err:
        segment_scene(*check_cloud(points[points[:, 2] < 1e-3], eye))
    assert err.value.field == "cloud" and "no object on the table" in err.value.message


def test_viewpoint_inside_the_box_is_refused(view):
    points, _ = view
    with pytest.raises(InputError) as err:
        check_cloud(points, np.array([0.0, 0.0, 0.03]))
    assert err.value.field == "cloud.viewpoint"


def test_viewpoint_inside_test_is_the_hull_of_the_object_and_its_footprint(view):
    points, eye = view
    scene = segment_scene(*check_cloud(points, eye))
    box = points[scene.clusters[0]]
    assert viewpoint_inside(box, scene.table, np.array([-0.02, -0.02, 0.01]))  # behind the seen faces
    assert not viewpoint_inside(box, scene.table, eye)
    assert not viewpoint_inside(box, scene.table, np.array([0.0, 0.0, 0.07]))  # just above the top


def test_viewpoint_in_the_table_plane_is_refused(view):
    points, _ = view
    with pytest.raises(InputError) as err:
        segment_scene(*check_cloud(points, np.array([2.0, 0.0, 0.0])))
    assert err.value.field == "cloud.viewpoint" and "table plane" in err.value.message


@pytest.mark.parametrize(
    "mutate, viewpoint, field, message",
    [
        (lambda p: np.where(np.arange(len(p))[:, None] == 5, np.nan, p), "eye", "cloud", "NaN or infinite"),
        (lambda p: np.where(np.arange(len(p))[:, None] == 7, np.inf, p), "eye", "cloud", "NaN or infinite"),
        (lambda p: p[:10], "eye", "cloud", "a template needs at least"),
        (lambda p: p, None, "cloud.viewpoint", "required"),
        (lambda p: p, [0.0, np.nan, 1.0], "cloud.viewpoint", "finite"),
    ],
)
def test_bad_cloud_or_viewpoint_names_the_field(view, mutate, viewpoint, field, message):
    points, eye = view
    with pytest.raises(InputError) as err:
        check_cloud(mutate(points), eye if viewpoint == "eye" else viewpoint)
    assert err.value.field == field and message in err.value.message


def test_segment_labels_are_table_zero_and_clusters_by_size(view):
    points, eye = view
    near = points[points[:, 2] > 0.008] + [0.0, 0.2, 0.0]
    cloud = np.concatenate([points, near[::2]])
    answer = describe_segmentation(cloud, eye)
    labels = answer["labels"]
    on_table = np.abs(cloud[:, 2]) < SceneParams().table_threshold
    above = cloud[:, 2] > SceneParams().min_height
    assert (labels[on_table & ~above] == 0).all()
    assert (labels[:len(points)][above[:len(points)]] == 1).all()  # the first box: the larger cluster
    assert (labels[len(points):] == 2).all()  # the half-sampled copy
    assert [c["points"] for c in answer["clusters"]] == [int(above[:len(points)].sum()), len(near[::2])]
    np.testing.assert_allclose(answer["clusters"][1]["centroid"], near[::2].mean(axis=0))
    np.testing.assert_allclose(answer["table"]["normal"], [0, 0, 1], atol=1e-3)


def test_voxel_thinning_keeps_the_first_point_of_each_cell_and_is_idempotent():
    from workers.shared.scene import voxel_thin

    points = np.random.default_rng(0).uniform(-0.1, 0.1, size=(5000, 3))
    keep, cell = voxel_thin(points, 0.01)
    cells = np.floor(points / 0.01).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    assert np.array_equal(keep, np.sort(first))
    assert np.array_equal(cells[keep[cell]], cells)  # every point's representative shares its cell
    again, _ = voxel_thin(points[keep], 0.01)
    assert np.array_equal(again, np.arange(len(keep)))


def test_a_denser_cloud_of_the_same_scene_segments_alike(view):
    points, eye = view
    dense = np.concatenate([points, points + np.random.default_rng(1).normal(0, 2e-4, points.shape)])
    scene, twice = segment_scene(*check_cloud(points, eye)), segment_scene(*check_cloud(dense, eye))
    np.testing.assert_allclose(twice.table.normal, scene.table.normal, atol=2e-3)
    assert len(twice.clusters) == 1 and abs(len(twice.clusters[0]) - 2 * len(scene.clusters[0])) <= 0.02 * len(dense)
