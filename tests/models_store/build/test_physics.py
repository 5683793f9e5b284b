"""The MuJoCo grasp trial on boxes and bars with known answers, its determinism and the parts cache."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from models_store.build.physics import (
    COLLISION,
    FAST_DECOMPOSITION,
    HELD,
    NO_CONTACT,
    PARTS_RECORD,
    SLIPPED,
    ConvexParts,
    GraspTrial,
    TrialParams,
    cached_parts,
    decompose,
)
from models_store.errors import InputError
from models_store.labels import LabelParams
from models_store.store import sha256_file
from workers.shared.gripper import Gripper

GRIPPER = Gripper()


def top_down(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """Hand frame approaching along world −z, closing along world x, TCP at ``(x, y, z)``."""
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    T[:3, 3] = x, y, z
    return T


def resting(mesh: trimesh.Trimesh) -> np.ndarray:
    """``T_table_object`` of a mesh centred at its origin, lying on the table."""
    T = np.eye(4)
    T[2, 3] = -mesh.bounds[0, 2]
    return T


def trial_of(mesh: trimesh.Trimesh, params: TrialParams = TrialParams()) -> GraspTrial:
    return GraspTrial(mesh, decompose(mesh), resting(mesh), GRIPPER, params)


@pytest.fixture(scope="module")
def cube() -> GraspTrial:
    return trial_of(trimesh.creation.box((0.05, 0.05, 0.05)))


def test_a_5cm_box_gripped_across_its_width_is_lifted_and_held(cube):
    result = cube(top_down(z=0.025 - 0.020), 0.020)  # TCP 2 cm below the top face
    assert result.outcome == HELD
    assert result.lift == pytest.approx(0.12, abs=0.005)
    assert result.slide < 0.002 and result.turn_deg < 1.0


def test_a_2mm_tube_wall_pinched_by_the_jaws_holds_because_the_pads_stop_on_it():
    # A cup's wall: one finger inside the tube, one outside. With MuJoCo's default 20 ms contact
    # spring the 40 N jaws sink 5.8 mm, through the 2 mm wall, and it slips out.
    tube = trimesh.creation.annulus(0.036, 0.038, 0.08)
    parts = decompose(tube)
    pinch = top_down(x=0.037, z=0.04 - 0.015), 0.015
    stiff = GraspTrial(tube, parts, resting(tube), GRIPPER)(*pinch)
    assert stiff.outcome == HELD and stiff.penetration < 0.002
    soft = GraspTrial(tube, parts, resting(tube), GRIPPER, TrialParams(contact_timeconst=0.02))(*pinch)
    assert soft.outcome != HELD and soft.penetration > 0.002


def test_the_same_grasp_10cm_beside_the_box_closes_on_nothing(cube):
    result = cube(top_down(x=0.10, z=0.025 - 0.020), 0.020)
    assert result.outcome == NO_CONTACT and result.lift == 0.0


def test_a_box_wider_than_the_aperture_collides_on_the_approach():
    """The 10 cm box cannot pass between fingers 8.5 cm apart: their tips land on its top face
    while the hand descends, before any closing (a collision, not a no-contact)."""
    wide = trial_of(trimesh.creation.box((0.10, 0.10, 0.05)))
    result = wide(top_down(z=0.025 - 0.020), 0.020)
    assert result.outcome == COLLISION
    assert result.sim_time < 0.2  # the approach had not ended: settle 0.03 s + the 0.0745 m approach at 0.2 m/s


def test_fingers_driven_into_the_table_collide(cube):
    """A horizontal approach 5 mm above the table puts the finger boxes (2 cm wide along y) through
    the plane: no guarded stop helps an approach that does not descend."""
    side = np.eye(4)
    side[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]  # closing along world y, approaching along world x
    side[:3, 3] = -0.01, 0.0, 0.005 - 0.025  # object frame: 5 mm above the table
    result = cube(side, 0.015)
    assert result.outcome == COLLISION
    assert result.sim_time <= 0.002  # at the pre-grasp, whose finger tips are 1 cm short of the box


def test_the_guarded_stop_keeps_a_deep_grasp_off_the_table(cube):
    """A 5 cm planned stand-off would drive the finger tips 2.75 cm into the table; the guarded
    approach stops 3 mm above it and the box is held."""
    result = cube(top_down(z=0.025 - 0.050), 0.050)
    assert result.outcome == HELD and result.lift == pytest.approx(0.12, abs=0.005)


def test_a_heavy_bar_slips_gripped_at_one_end_and_holds_at_its_centre():
    """A 2.1 kg steel bar 30 cm long: at the centre the grip's friction carries its 21 N weight;
    13 cm from the centre the 2.7 N m moment about the closing axis turns it in the pads."""
    bar = trial_of(trimesh.creation.box((0.03, 0.30, 0.03)), TrialParams(density=7800.0))
    centre, end = bar(top_down(z=0.015 - 0.008), 0.008), bar(top_down(y=0.13, z=0.015 - 0.008), 0.008)
    assert centre.outcome == HELD and centre.lift > 0.11
    assert end.outcome == SLIPPED and end.turn_deg > 20.0 and end.lift < 0.10


def test_a_trial_is_deterministic_and_independent_of_the_trials_before(cube):
    grasp = top_down(x=0.004, z=0.0), 0.020
    first = cube(*grasp)
    cube(top_down(x=0.10), 0.020)
    again = cube(*grasp)
    assert first == again and first.outcome == HELD


def test_trial_params_take_the_labellers_friction_density_and_clearance():
    params = TrialParams.of(LabelParams(friction=0.3, density=900.0, table_clearance=0.004), hold=0.1)
    assert (params.friction, params.density, params.table_clearance, params.hold) == (0.3, 900.0, 0.004, 0.1)


def test_low_friction_lets_the_box_slip():
    """μ = 0.05: 2 × 0.05 × 40 N = 4 N of friction, the 5 cm box at 20,000 kg/m³ weighs 24.5 N."""
    heavy = trial_of(trimesh.creation.box((0.05, 0.05, 0.05)), TrialParams(friction=0.05, density=20000.0))
    assert heavy(top_down(z=0.005), 0.020).outcome == SLIPPED


def test_convex_parts_of_an_l_shape_cover_it_and_are_cached(tmp_path):
    leg = trimesh.creation.box((0.06, 0.02, 0.02))
    foot = trimesh.creation.box((0.02, 0.02, 0.06))
    foot.apply_translation((0.02, 0.0, 0.02))
    ell = trimesh.boolean.union([leg, foot])
    assert ell.is_watertight and not ell.is_convex
    parts = cached_parts(ell, tmp_path, FAST_DECOMPOSITION)
    assert len(parts) >= 2
    hulls = [trimesh.Trimesh(*parts.part(i)).convex_hull for i in range(len(parts))]
    assert sum(h.volume for h in hulls) == pytest.approx(ell.volume, rel=0.15)
    assert all(h.bounds[0].min() >= ell.bounds[0].min() - 0.003 for h in hulls)
    stamp = (tmp_path / "convex_vertices.npy").stat().st_mtime_ns
    again = cached_parts(ell, tmp_path, FAST_DECOMPOSITION)  # read back, not decomposed again
    assert (tmp_path / "convex_vertices.npy").stat().st_mtime_ns == stamp
    assert all(np.array_equal(getattr(parts, k), getattr(again, k)) for k in ("vertices", "faces", "vertex_offsets"))
    other = cached_parts(ell, tmp_path, {**FAST_DECOMPOSITION, "seed": 1})  # another key: recomputed
    assert (tmp_path / "convex_vertices.npy").stat().st_mtime_ns != stamp and len(other) >= 2


def test_a_cached_part_file_that_fails_its_checksum_is_decomposed_again(tmp_path):
    box = trimesh.creation.box((0.05, 0.03, 0.02))
    parts = cached_parts(box, tmp_path, FAST_DECOMPOSITION)
    record = json.loads((tmp_path / PARTS_RECORD).read_text())
    assert set(record["files"]) == {f"convex_{k}.npy" for k in ("vertices", "faces", "vertex_offsets", "face_offsets")}
    damaged = np.load(tmp_path / "convex_vertices.npy") + 0.01  # a corrupted cache, still a valid array
    np.save(tmp_path / "convex_vertices.npy", damaged)
    again = cached_parts(box, tmp_path, FAST_DECOMPOSITION)
    assert np.array_equal(again.vertices, parts.vertices)  # not the damaged file's
    assert sha256_file(tmp_path / "convex_vertices.npy") == record["files"]["convex_vertices.npy"]


def test_a_convex_mesh_is_its_own_single_part():
    box = trimesh.creation.box((0.05, 0.03, 0.02))
    parts = decompose(box)
    assert isinstance(parts, ConvexParts) and len(parts) == 1
    assert trimesh.Trimesh(*parts.part(0)).volume == pytest.approx(box.volume)


def test_the_trial_refuses_a_mesh_without_volume():
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(InputError, match="watertight"):
        GraspTrial(flat, ConvexParts.of([(flat.vertices, flat.faces)]), np.eye(4), GRIPPER)
