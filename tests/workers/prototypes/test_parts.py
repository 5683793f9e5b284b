"""Part candidates: ROIs sized from the gripper, surface cut in the hand frame ([Detry13] §III-B)."""
from __future__ import annotations

import numpy as np
import trimesh

from workers.prototypes.parts import PartParams, cut_parts, default_rois, in_box, sample_surface
from workers.shared.geometry import compose
from workers.shared.gripper import Gripper


def test_default_rois_grow_and_are_sized_from_the_gripper():
    rois = default_rois(Gripper())
    assert np.allclose(rois[:, 0, 0], -0.0525) and np.allclose(rois[:, 1, 0], 0.0525)  # jaws' outer faces
    assert np.allclose(rois[:, 0, 2], -0.0225)  # the palm face
    assert np.allclose(rois[:, 1, 1], [0.02, 0.04, 0.08]) and np.allclose(rois[:, 1, 2], [0.0225, 0.045, 0.0675])
    wider = default_rois(Gripper(max_aperture=0.1, finger_width=0.03, finger_thickness=0.01, finger_length=0.05,
                                 palm_depth=0.02))
    assert np.allclose(wider[2, 1], [0.06, 0.12, 0.075])


def test_parts_are_the_surface_inside_each_roi_in_the_hand_frame():
    mesh = trimesh.creation.box(extents=[0.04, 0.3, 0.3])  # a slab the hand grasps across x
    rng = np.random.default_rng(0)
    points, normals = sample_surface(mesh, 0.004, rng)
    assert np.allclose(np.abs(normals).max(axis=1), 1.0)
    # hand 0.1 m up the slab along +y of the object, approaching along object −z, closing along x
    T_object_hand = compose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.1, 0.16])
    parts = cut_parts(3, points, normals, T_object_hand, default_rois(Gripper()), PartParams(spacing=0.004), rng)
    assert [p.roi for p in parts] == [0, 1, 2] and all(p.example == 3 for p in parts)
    sizes = [len(p.points) for p in parts]
    assert sizes[0] < sizes[1] < sizes[2] <= PartParams().max_points
    for p, box in zip(parts, default_rois(Gripper())):
        assert in_box(p.points, box).all()
        # hand frame: the slab's sides are x = ±0.02, its top z = +0.01 and its end y = −0.05
        on_sides = np.isclose(np.abs(p.points[:, 0]), 0.02)
        on_top = np.isclose(p.points[:, 2], 0.01)
        on_end = np.isclose(p.points[:, 1], -0.05)
        assert (on_sides | on_top | on_end).all() and on_sides.any() and on_top.any()
    assert not np.isclose(parts[0].points[:, 1], -0.05).any() and np.isclose(parts[2].points[:, 1], -0.05).any()


def test_a_roi_with_too_few_points_gives_no_part():
    mesh = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    rng = np.random.default_rng(0)
    points, normals = sample_surface(mesh, 0.004, rng)
    far = compose(np.eye(3), [1.0, 0.0, 0.0])
    assert cut_parts(0, points, normals, far, default_rois(Gripper()), PartParams(), rng) == []
