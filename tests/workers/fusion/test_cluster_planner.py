"""Cluster planner: bounding box, table-respecting candidates, and the raw heuristic on a known box."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from workers.fusion.cluster_planner import bounding_box, propose, raw_scores
from workers.shared.geometry import compose
from workers.shared.gripper import Gripper


def box_cluster(extents=(0.05, 0.12, 0.10), yaw=0.4, n=3000) -> np.ndarray:
    """Points on the surface of a box resting on z = 0, yawed (a complete, noise-free cluster)."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation([0, 0, extents[2] / 2])
    c, s = np.cos(yaw), np.sin(yaw)
    mesh.apply_transform(compose(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.array([0.3, 0.1, 0])))
    points, _ = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(points)


def test_bounding_box_recovers_the_box_extents_and_axes():
    box = bounding_box(box_cluster())
    np.testing.assert_allclose(np.sort(box.extents[:2]), [0.05, 0.12], atol=2e-3)
    assert box.extents[2] == pytest.approx(0.10, abs=2e-3)
    np.testing.assert_allclose(box.centre, [0.3, 0.1, 0.05], atol=2e-3)
    assert abs(abs(box.axes[:, 0] @ [np.cos(0.4 + np.pi / 2), np.sin(0.4 + np.pi / 2), 0]) - 1) < 1e-3


def test_candidates_keep_every_hand_corner_above_the_table():
    gripper = Gripper()
    poses, depth = propose(box_cluster(extents=(0.05, 0.12, 0.03)), gripper, clearance=0.002)
    assert len(depth) == len(poses) and (depth > 0).all()
    corners = np.concatenate([b[np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T,
                                np.arange(3)] for b in gripper.boxes()])
    z = np.einsum("kj,mj->mk", corners, poses[:, 2, :3]) + poses[:, 2, 3:4]
    assert z.min() >= 0.002 - 1e-9


def test_closing_across_the_narrow_side_beats_the_wide_side_and_a_collision_scores_zero():
    gripper = Gripper()
    points = box_cluster()
    box = bounding_box(points)
    down = np.array([0.0, 0.0, -1.0])
    minor, major = box.axes[:, 1], box.axes[:, 0]  # 0.05 m and 0.12 m sides
    tcp = box.centre + [0, 0, 0.05 - 0.02]
    narrow = compose(np.column_stack([minor, np.cross(down, minor), down]), tcp)
    wide = compose(np.column_stack([major, np.cross(down, major), down]), tcp)
    inside = compose(np.column_stack([minor, np.cross(down, minor), down]), box.centre + minor * 0.045)
    s = raw_scores(np.stack([narrow, wide, inside]), points, box, gripper)
    assert s[0] > 0.3 and s[1] == 0.0 and s[2] == 0.0  # 0.12 m exceeds the 0.085 m aperture; a finger in the box
