"""Candidate grasps: TCPs on the template z axis at the store's stand-offs; client poses linked to the surface."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.pipeline import DEFAULT_STANDOFFS, N_ROLLS
from models_store.errors import InputError
from tests.scenes import box_view
from workers.classify.candidates import client_templates, sample_origins, sampled_candidates, stratified_sample
from workers.shared.geometry import compose
from workers.shared.normals import estimate_normals
from workers.shared.scene import check_cloud, segment_scene

STANDOFFS = np.asarray(DEFAULT_STANDOFFS)
#: Hand axes approaching along −x (the box's +x face), closing along +z: columns x, y, z.
APPROACH_MINUS_X = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def scene():
    points, eye = box_view(size=0.06)
    return points, eye, segment_scene(*check_cloud(points, eye))


@pytest.fixture(scope="module")
def candidates(scene):
    points, eye, seg = scene
    index = sample_origins(seg, points, 40, 0.015, np.random.default_rng(0))
    normals = estimate_normals(points, eye)[index]
    return sampled_candidates(index, points[index], normals, seg.table.normal, STANDOFFS, N_ROLLS), normals


def test_origins_are_distinct_object_points(scene):
    points, _, seg = scene
    index = sample_origins(seg, points, 40, 0.015, np.random.default_rng(0))
    assert len(np.unique(index)) == 40
    assert np.isin(index, seg.clusters[0]).all()
    assert len(sample_origins(seg, points, 10**6, 0.015, np.random.default_rng(0))) == len(seg.object_points)


def test_stratified_sampling_gives_a_thin_part_its_share_of_voxels_not_of_points():
    # a dense 10 x 10 cm face (10,000 points, 100 voxels of 1 cm) beside a sparse 10 cm rod
    # (100 points, 10 voxels): drawn by voxel the rod gets 10 of 110 origins, drawn by point about 1
    rng = np.random.default_rng(0)
    face = np.column_stack([rng.uniform(0, 0.1, 10_000), rng.uniform(0, 0.1, 10_000), np.zeros(10_000)])
    rod = np.column_stack([np.linspace(0.0005, 0.0995, 100), np.full(100, 0.2), np.full(100, 0.05)])
    points = np.vstack([face, rod])
    index = stratified_sample(points, 110, 0.01, np.random.default_rng(1))
    assert len(np.unique(index)) == 110
    # every occupied voxel gives one point before any gives two: all 10 rod voxels are drawn
    assert (index >= 10_000).sum() == 10
    uniform = stratified_sample(points, 110, 0.0, np.random.default_rng(1))
    assert (uniform >= 10_000).sum() <= 5


def test_tcp_lies_on_the_template_z_axis_at_each_standoff(candidates):
    cand, _ = candidates
    z = cand.frames[:, :, 2]
    tcp = cand.poses[..., :3, 3]  # (g, r, s, 3)
    expected = cand.origins[:, None, None, :] + STANDOFFS[None, None, :, None] * z[:, None, None, :]
    assert np.allclose(tcp, expected, atol=1e-12)
    assert np.allclose(cand.poses[..., :3, 2], z[:, None, None, :])  # every roll approaches along z


def test_approach_is_into_the_surface_and_rolls_are_45_degrees_apart(candidates):
    cand, normals = candidates
    assert np.allclose(cand.frames[:, :, 2], -normals)
    x = cand.poses[:, :, 0, :3, 0]  # closing direction per roll
    cos = np.einsum("gi,gri->gr", x[:, 0], x)
    assert np.allclose(cos, np.cos(np.radians(45.0) * np.arange(N_ROLLS)), atol=1e-9)


def test_roll_zero_closes_parallel_to_the_table(scene, candidates):
    cand, normals = candidates
    side = np.abs(normals[:, 2]) < 0.9  # the box's side faces
    assert side.any()
    assert np.allclose(cand.frames[side, :, 0] @ scene[2].table.normal, 0.0, atol=1e-12)


def test_client_pose_links_to_where_its_axis_meets_the_surface(scene):
    points, _, _ = scene
    R = APPROACH_MINUS_X
    poses = np.stack([compose(R, [0.03 - d, 0.01, 0.03]) for d in (0.021, 0.009)])
    linked = client_templates(points, poses, STANDOFFS, reach=0.06, axis_radius=0.005)
    assert np.allclose(linked.origins[:, 0], 0.03, atol=1e-3)  # on the face x = 0.03
    assert np.allclose(linked.origins[:, 1:], [[0.01, 0.03]] * 2)
    assert np.allclose(linked.depth, [0.021, 0.009], atol=1e-3)
    assert linked.standoff.tolist() == [1, 0]
    assert np.allclose(linked.frames, R)


def test_client_pose_aimed_at_nothing_is_an_input_error_naming_it(scene):
    points, _, _ = scene
    up = compose(np.diag([1.0, -1.0, -1.0]), [0.5, 0.5, 0.3])  # approaching −z far from the box, above the table
    good = compose(APPROACH_MINUS_X, [0.02, 0.0, 0.03])
    with pytest.raises(InputError) as err:
        client_templates(points, np.stack([good, up]), STANDOFFS, reach=0.06, axis_radius=0.005)
    assert err.value.field == "grasps.1"
