"""Known-answer tests of the grasp labeller (issue 2: cylinder, wide box, air, robustness)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from models_store.build.labeller import FAILURES, GraspLabeller
from models_store.errors import InputError
from models_store.labels import LabelParams
from workers.shared.gripper import Gripper

GRIPPER = Gripper()


def upright_cylinder(diameter: float, height: float = 0.12) -> trimesh.Trimesh:
    mesh = trimesh.creation.cylinder(radius=diameter / 2, height=height, sections=64)
    mesh.apply_translation([0, 0, height / 2])
    return mesh


def side_grasp(position, approach=(1.0, 0.0, 0.0), closing=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Hand frame with +z along ``approach`` and +x along ``closing`` at ``position`` (table frame)."""
    z, x = np.asarray(approach, float), np.asarray(closing, float)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, position
    return T[None]


def failure(labeller: GraspLabeller, pose: np.ndarray) -> str:
    return FAILURES[int(labeller.evaluate(pose).failure[0])]


def test_side_grasp_on_a_4cm_cylinder_with_tcp_on_the_axis_succeeds():
    labeller = GraspLabeller(upright_cylinder(0.04), GRIPPER)
    outcome = labeller.evaluate(side_grasp([0, 0, 0.06]))
    assert FAILURES[outcome.failure[0]] == "ok"
    assert outcome.width[0] == pytest.approx(0.04, abs=1e-3)
    # contacts on the cylinder wall, opposite each other across the axis
    np.testing.assert_allclose(outcome.contacts[0, :, 1], [-0.02, 0.02], atol=1e-3)
    np.testing.assert_allclose(outcome.normals[0, :, 1], [-1.0, 1.0], atol=1e-2)


def test_robust_label_of_the_centred_cylinder_grasp_is_positive():
    labeller = GraspLabeller(upright_cylinder(0.04), GRIPPER)
    probability, label, _ = labeller.label(side_grasp([0, 0, 0.06]), np.random.default_rng(0))
    assert probability[0] >= 0.8 and label[0] == 1


def test_palm_collides_with_a_7cm_cylinder_when_the_tcp_is_on_its_axis():
    # the palm starts L/2 = 22.5 mm behind the TCP: inside a 35 mm radius
    labeller = GraspLabeller(upright_cylinder(0.07), GRIPPER)
    assert failure(labeller, side_grasp([0, 0, 0.06])) == "collision"
    # backed off so the palm clears the wall, the same cylinder is graspable
    assert failure(labeller, side_grasp([-0.015, 0, 0.06])) == "ok"


def test_a_box_wider_than_the_aperture_fails():
    box = trimesh.creation.box(extents=[0.05, 0.10, 0.10])
    box.apply_translation([0, 0, 0.05])
    labeller = GraspLabeller(box, GRIPPER)
    # TCP 5 mm behind the box centre: the palm clears the back face, the open fingers do not
    probability, label, nominal = labeller.label(side_grasp([-0.005, 0, 0.05]), np.random.default_rng(0))
    assert FAILURES[nominal.failure[0]] == "collision"
    assert probability[0] == 0.0 and label[0] == 0


def test_a_box_narrower_than_the_aperture_is_held():
    box = trimesh.creation.box(extents=[0.05, 0.06, 0.10])
    box.apply_translation([0, 0, 0.05])
    outcome = GraspLabeller(box, GRIPPER).evaluate(side_grasp([-0.005, 0, 0.05]))
    assert FAILURES[outcome.failure[0]] == "ok"
    assert outcome.width[0] == pytest.approx(0.06, abs=1e-4)


def test_a_grasp_in_air_has_no_contact():
    labeller = GraspLabeller(upright_cylinder(0.04), GRIPPER)
    assert failure(labeller, side_grasp([0.3, 0.3, 0.2])) == "no_contact"


def test_fingers_below_the_table_collide_and_without_table_they_do_not():
    mesh = upright_cylinder(0.04)
    low = side_grasp([0, 0, 0.005])  # fingers span 10 mm in table z around a TCP 5 mm high
    assert failure(GraspLabeller(mesh, GRIPPER), low) == "collision"
    assert failure(GraspLabeller(mesh, GRIPPER, table=False), low) != "collision"


def wedge(half_width: float, face_angle_deg: float, height: float = 0.1) -> trimesh.Trimesh:
    """A prism on the table whose two slanted side faces have normals ``face_angle_deg`` from ±y.

    Cross-section: the triangle (0, −w), (0, +w), (w / tan α, 0) in the table's x–y plane.
    """
    apex = half_width / np.tan(np.radians(face_angle_deg))
    section = np.array([[0.0, -half_width], [0.0, half_width], [apex, 0.0]])
    corners = np.vstack([np.column_stack([section, np.full(3, z)]) for z in (0.0, height)])
    return trimesh.convex.convex_hull(corners)


def test_contacts_on_faces_steeper_than_the_friction_cone_slip_and_hold_with_more_friction():
    prism = wedge(0.03, face_angle_deg=40.0)  # atan(0.5) = 26.6 deg < 40 deg < atan(2) = 63.4 deg
    pose = side_grasp([0.012, 0.0, 0.08], approach=(0, 0, -1), closing=(0, 1, 0))
    slippery = GraspLabeller(prism, GRIPPER, LabelParams(friction=0.5))
    grippy = GraspLabeller(prism, GRIPPER, LabelParams(friction=2.0))
    assert failure(slippery, pose) == "friction_cone"
    outcome = grippy.evaluate(pose)
    assert FAILURES[outcome.failure[0]] == "ok"
    expected = np.array([[np.sin(np.radians(40)), -np.cos(np.radians(40)), 0],
                         [np.sin(np.radians(40)), np.cos(np.radians(40)), 0]])
    np.testing.assert_allclose(outcome.normals[0], expected, atol=1e-3)


def test_a_heavy_object_gripped_far_from_its_centre_of_mass_twists_out():
    bar = trimesh.creation.box(extents=[0.40, 0.04, 0.04])
    bar.apply_translation([0, 0, 0.02])
    pose = side_grasp([0.18, 0.0, 0.03], approach=(0, 0, -1), closing=(0, 1, 0))
    light = GraspLabeller(bar, GRIPPER, LabelParams(density=100.0))
    heavy = GraspLabeller(bar, GRIPPER, LabelParams(density=8000.0))
    assert failure(light, pose) == "ok"
    assert failure(heavy, pose) == "wrench"


def tilted_wall(tilt_deg: float) -> trimesh.Trimesh:
    """A 5 mm wall, 60 mm long (x) and 71 mm tall, leaning ``tilt_deg`` about x: its faces' normals
    are (0, ±cos, ±sin) of the tilt, so they diverge from parallel pads closing along y."""
    wall = trimesh.creation.box(extents=[0.06, 0.005, 0.071])
    wall.apply_translation([0, 0, 0.0355])
    wall.apply_transform(trimesh.transformations.rotation_matrix(np.radians(tilt_deg), [1, 0, 0], [0, 0, 0.0355]))
    return wall


# from above, closing across the wall; the pads (z ± 22.5 mm) lie on it, the palm clears its top
WALL_GRASP = side_grasp([0.0, 0.0, 0.05], approach=(0, 0, -1), closing=(0, 1, 0))


def test_rigid_pads_pinch_a_leaning_wall_at_opposite_pad_ends_and_it_slips():
    # leaning 4 deg, the wall shifts 2.5 mm sideways over the 36 mm between the end pad cells, so
    # each rigid pad meets it at the opposite end from the other
    outcome = GraspLabeller(tilted_wall(4.0), GRIPPER, table=False).evaluate(WALL_GRASP)
    assert FAILURES[outcome.failure[0]] == "friction_cone"
    rise = np.diff(outcome.contacts[0, :, 2])[0]
    assert abs(rise) > 0.02  # the closing line climbs more than 20 mm across a 5 mm wall


def test_compliant_pads_seat_a_leaning_wall_and_hold_it_across_the_pad_normal():
    params = LabelParams(pad_compliance=0.002)
    outcome = GraspLabeller(tilted_wall(4.0), GRIPPER, params, table=False).evaluate(WALL_GRASP)
    assert FAILURES[outcome.failure[0]] == "ok"
    c = outcome.contacts[0]
    np.testing.assert_allclose(c[0, [0, 2]], c[1, [0, 2]], atol=1e-9)  # seated: the closing line is the pad normal (y)
    assert abs(c[1, 1] - c[0, 1]) == pytest.approx(outcome.width[0], abs=1e-6)
    tilt = np.degrees(np.arccos(np.abs(outcome.normals[0, :, 1])))
    np.testing.assert_allclose(tilt, [4.0, 4.0], atol=0.2)


def test_a_wall_leaning_past_what_the_pads_absorb_still_slips_with_compliant_pads():
    # 20 deg: 3.3 mm between neighbouring pad cells, more than the 2 mm layer, so the patches
    # do not face each other and the contacts stay at opposite pad ends
    params = LabelParams(pad_compliance=0.002)
    assert failure(GraspLabeller(tilted_wall(20.0), GRIPPER, params, table=False), WALL_GRASP) == "friction_cone"


def test_with_params_relabels_the_same_mesh_with_other_parameters():
    rigid = GraspLabeller(tilted_wall(4.0), GRIPPER, table=False)
    compliant = rigid.with_params(LabelParams(pad_compliance=0.002, density=1000.0))
    assert failure(rigid, WALL_GRASP) == "friction_cone" and failure(compliant, WALL_GRASP) == "ok"
    assert compliant.mass == pytest.approx(2 * rigid.mass)
    with pytest.raises(InputError, match="pad_compliance"):
        LabelParams(pad_compliance=-0.001)


def test_labels_are_deterministic_for_a_generator_seed():
    labeller = GraspLabeller(upright_cylinder(0.05), GRIPPER)
    poses = np.concatenate([side_grasp([x, 0, 0.06]) for x in np.linspace(-0.02, 0.02, 5)])
    a = labeller.label(poses, np.random.default_rng(3))[0]
    b = labeller.label(poses, np.random.default_rng(3))[0]
    np.testing.assert_array_equal(a, b)


def test_mass_and_centre_of_mass_come_from_density_and_mesh():
    mesh = upright_cylinder(0.04, 0.10)
    labeller = GraspLabeller(mesh, GRIPPER, LabelParams(density=1000.0))
    assert labeller.mass == pytest.approx(1000.0 * mesh.volume, rel=1e-9)
    np.testing.assert_allclose(labeller.com, [0, 0, 0.05], atol=1e-6)


def test_bad_poses_and_open_meshes_are_refused_naming_the_field():
    labeller = GraspLabeller(upright_cylinder(0.04), GRIPPER)
    with pytest.raises(InputError, match="poses"):
        labeller.evaluate(np.eye(4))
    bad = side_grasp([0, 0, 0.06])
    bad[0, 0, 3] = np.nan
    with pytest.raises(InputError, match="poses"):
        labeller.evaluate(bad)
    open_mesh = upright_cylinder(0.04)
    open_mesh.update_faces(np.arange(len(open_mesh.faces) - 2))
    with pytest.raises(InputError, match="mesh_table"):
        GraspLabeller(open_mesh, GRIPPER)


def test_a_perturbed_execution_stops_above_the_table_instead_of_colliding():
    # a flat 10 mm bar taken from above with the tips stopped 3 mm above the table: executed
    # poses dip by up to a few mm, and the guarded approach stops each of them on the table again
    bar = trimesh.creation.box(extents=[0.2, 0.03, 0.01])
    bar.apply_translation([0, 0, 0.005])
    pose = side_grasp([0.0, 0.0, 0.003 + GRIPPER.finger_length / 2], approach=(0, 0, -1), closing=(0, 1, 0))
    labeller = GraspLabeller(bar, GRIPPER, LabelParams(table_clearance=0.003))
    executed = labeller.executed(pose - np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.002], [0, 0, 0, 0]]))
    assert executed[0, 2, 3] == pytest.approx(pose[0, 2, 3])  # lifted back to the clearance
    probability, label, nominal = labeller.label(pose, np.random.default_rng(0))
    assert FAILURES[nominal.failure[0]] == "ok" and label[0] == 1
