"""Simulated suction dataset ([Veres20] §III): shapes, physics, readings, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from models_store.build.suction import (
    ATTEMPTS_PER_CONFIGURATION,
    CELL,
    GRAVITY,
    HEIGHT,
    SHAPES,
    CupModel,
    SensorModel,
    SuctionDataset,
    configurations,
    lift_holds,
    lift_readings,
    mass_properties,
    simulate_attempts,
    simulate_dataset,
    success_probability,
    yaw_matrices,
)

CUP = CupModel()
NOISELESS = SensorModel(force_noise=0.0, torque_noise=0.0, force_bias=0.0, torque_bias=0.0,
                        contact_sigma=0.0)
# the weakest seal and the hardest lift the cup model draws, and the strongest and gentlest
WORST = (CUP.vacuum_range[0], CUP.lift_accel_range[1])
BEST = (CUP.vacuum_range[1], CUP.lift_accel_range[0])


def filled(*cells: int) -> np.ndarray:
    out = np.zeros(9, dtype=bool)
    out[list(cells)] = True
    return out


@pytest.fixture(scope="module")
def dataset() -> SuctionDataset:
    return simulate_dataset(seed=3, attempts_per_config=12)


# -- shapes ([Veres20] Table I) ----------------------------------------------------------------

@pytest.mark.parametrize("name, cells, extent_mm", [
    ("L", 4, (120, 80)), ("straight", 4, (160, 40)), ("S", 4, (120, 80)), ("T", 4, (120, 80)),
    ("square", 4, (80, 80)), ("long_L", 6, (200, 80)), ("F", 6, (160, 80)),
    ("banana", 7, (218, 80)), ("d", 9, (160, 120)),
])
def test_shapes_have_table_one_cells_and_extents(name, cells, extent_mm):
    shape = SHAPES[name]
    assert shape.n_cells == cells
    np.testing.assert_allclose(shape.extent * 1000, extent_mm, atol=1e-6)


def test_raster_area_matches_the_cells():
    for shape in SHAPES.values():
        _, cells = shape.raster(0.001)
        area = (cells >= 0).sum() * 1e-6
        assert area == pytest.approx(shape.cell_areas.sum(), rel=0.02), shape.name


def test_empty_shell_centre_of_mass_is_the_area_centroid_and_a_fill_pulls_it():
    mass, com = mass_properties(SHAPES["square"], filled())
    assert mass == pytest.approx(0.080)
    np.testing.assert_allclose(com, [0.04, 0.04, HEIGHT / 2])
    # straight bar, fill in cell 0 (centre x = 20 mm): (4·20 g·80 mm + 202 g·20 mm) / 282 g
    mass, com = mass_properties(SHAPES["straight"], filled(0))
    assert mass == pytest.approx(0.282)
    assert com[0] == pytest.approx((0.080 * 0.08 + 0.202 * 0.02) / 0.282)
    assert SHAPES["banana"].fill_mass == pytest.approx(0.140)


def test_grasp_region_keeps_the_inner_sixty_percent_of_the_distance_transform():
    # a 40 mm bar on 2 mm pixels: the transform (to the nearest background pixel centre) peaks
    # at 20 mm, so the region keeps pixels with ≥ 12 mm: the strip within 9 mm of the centre line
    region = SHAPES["straight"].grasp_region()
    offsets = np.unique(np.round(np.abs(region[:, 1] - CELL / 2) * 1000))
    assert offsets.tolist() == [1.0, 3.0, 5.0, 7.0, 9.0]
    assert region[:, 0].min() == pytest.approx(0.011) and region[:, 0].max() == pytest.approx(0.149)


def test_configurations_follow_section_three_b():
    configs = configurations(seed=0)
    per_shape = {name: [c for n, c in configs if n == name] for name in SHAPES}
    assert len(per_shape["square"]) == 1 + 4 + 6  # all 0/1/2-cell subsets
    assert len(per_shape["long_L"]) == 1 + 6 + 15
    for name in ("F", "banana", "d"):
        assert sorted(len(c) for c in per_shape[name]) == [0, 1, 1, 2, 2]
        assert len(set(per_shape[name])) == 5
    assert len(configs) == 92


# -- suction physics --------------------------------------------------------------------------

def test_grasp_over_the_centre_of_mass_of_a_light_object_holds():
    mass, com = mass_properties(SHAPES["square"], filled())
    for vacuum, accel in (WORST, BEST):
        assert lift_holds(mass, com[:2], com[:2], np.array(vacuum), np.array(accel), CUP)


def test_grasp_far_from_the_fill_of_a_heavy_shape_peels():
    shape = SHAPES["long_L"]  # cells 0…4 along x, 5 up at the end; fill the two far-left cells
    mass, com = mass_properties(shape, filled(0, 1))
    far = shape.cell_centroids[4]  # ≈ 120 mm from the centre of mass
    for vacuum, accel in (WORST, BEST):
        assert not lift_holds(mass, com[:2], far, np.array(vacuum), np.array(accel), CUP)
    # the same mass right over the centre of mass, with the strongest seal, holds
    assert lift_holds(mass, com[:2], com[:2], np.array(BEST[0]), np.array(BEST[1]), CUP)


def test_peel_limit_is_the_lip_moment_balance():
    # W·d = a·(F_s − W): exactly at the limit it holds, a millimetre further it peels
    mass, vacuum, accel = 0.3, 70e3, 1.0
    load = mass * (GRAVITY + accel)
    f_s = vacuum * np.pi * CUP.radius**2
    d = CUP.radius * (f_s - load) / load
    holds = lift_holds(mass, np.zeros(2), np.array([[d - 1e-6, 0.0], [d + 1e-3, 0.0]]),
                       np.array(vacuum), np.array(accel), CUP)
    assert holds.tolist() == [True, False]


def test_too_heavy_for_the_seal_fails_even_over_the_centre_of_mass():
    f_s = CUP.vacuum_range[1] * np.pi * CUP.radius**2
    assert not lift_holds(f_s / GRAVITY, np.zeros(2), np.zeros(2), np.array(CUP.vacuum_range[1]),
                          np.array(0.0), CUP)


def test_lift_torque_locates_the_centre_of_mass():
    shape = SHAPES["T"]
    mass, com = mass_properties(shape, filled(1))
    contact = np.array([[0.05, 0.02, HEIGHT], [0.07, 0.025, HEIGHT]])
    yaw = np.array([0.0, 1.1])
    R = yaw_matrices(yaw)
    force, torque = lift_readings(np.array([True, True]), mass, com, contact, R, NOISELESS,
                                  np.random.default_rng(0))
    np.testing.assert_allclose(force, [[0, 0, -mass * GRAVITY]] * 2, atol=1e-12)
    # τ = r × (0, 0, −m g) = m g (−r_y, r_x, 0): the lever arm in the table frame is
    # r_xy = (τ_y, −τ_x) / (m g); rotated back to the object frame it points to the CoM
    r_table = np.column_stack([torque[:, 1], -torque[:, 0], np.zeros(2)]) / (mass * GRAVITY)
    r_object = np.einsum("nji,nj->ni", R, r_table)
    np.testing.assert_allclose(contact[:, :2] + r_object[:, :2], [com[:2]] * 2, atol=1e-12)
    assert np.allclose(torque[:, 2], 0.0)


def test_dropped_object_reads_only_noise():
    sensor = SensorModel()
    force, torque = lift_readings(np.zeros(2000, dtype=bool), 0.5, np.zeros(3),
                                  np.zeros((2000, 3)), yaw_matrices(np.zeros(2000)), sensor,
                                  np.random.default_rng(1))
    assert np.abs(force.mean(axis=0)).max() < 0.02
    assert force.std(axis=0) == pytest.approx([sensor.force_sigma] * 3, rel=0.1)
    assert torque.std(axis=0) == pytest.approx([sensor.torque_sigma] * 3, rel=0.1)


def test_attempt_variability_changes_outcomes_near_the_limit():
    # one filled cell: grasps ≈ 3 cm from the centre of mass succeed only on good attempts
    shape = SHAPES["straight"]
    fill = filled(0)
    mass, com = mass_properties(shape, fill)
    points = np.array([[com[0] + 0.03, CELL / 2]] * 400)
    sim = simulate_attempts(shape, fill, points, np.zeros(400), np.random.default_rng(2))
    assert 0.1 < sim["success"].mean() < 0.9
    p = success_probability(shape, fill, points[:1], np.random.default_rng(3), n_draws=2000)
    assert p[0] == pytest.approx(sim["success"].mean(), abs=0.08)


def test_success_probability_is_high_over_the_centre_and_low_far_off():
    shape = SHAPES["d"]
    fill = filled(3, 4)
    _, com = mass_properties(shape, fill)
    xy, dt = shape.distance_transform()
    far = xy[np.argmax(np.linalg.norm(xy - com[:2], axis=1))]
    p = success_probability(shape, fill, np.array([com[:2], far]), np.random.default_rng(0))
    assert p[0] > 0.9 and p[1] == 0.0


# -- dataset ----------------------------------------------------------------------------------

def test_dataset_is_deterministic_for_a_seed(dataset, tmp_path):
    again = simulate_dataset(seed=3, attempts_per_config=12)
    other = simulate_dataset(seed=4, attempts_per_config=12)
    dataset.save(tmp_path / "a.npz")
    again.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert not np.array_equal(dataset.attempt_grasp, other.attempt_grasp)


def test_dataset_round_trips_through_its_file(dataset, tmp_path):
    dataset.save(tmp_path / "d.npz")
    loaded = SuctionDataset.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(loaded.attempt_torque, dataset.attempt_torque)
    assert loaded.parameters == dataset.parameters


def test_dataset_has_the_attempts_and_outcome_mix_of_section_three(dataset):
    assert dataset.n_configs == 92
    assert np.bincount(dataset.attempt_config).tolist() == [12] * 92
    empty = dataset.config_filled.sum(axis=1) == 0
    rate = lambda mask: dataset.attempt_success[np.isin(dataset.attempt_config,
                                                        np.flatnonzero(mask))].mean()
    two = dataset.config_filled.sum(axis=1) == 2
    assert rate(empty) > 0.85 and rate(two) < 0.4
    assert ATTEMPTS_PER_CONFIGURATION == 50


def test_grasps_lie_in_the_region_and_observations_are_the_posed_top_surface(dataset):
    for a in (0, 500, 1000):
        shape = dataset.shape(dataset.attempt_config[a])
        region = shape.grasp_region()
        assert np.min(np.linalg.norm(region - dataset.attempt_grasp[a, :2], axis=1)) < 1e-12
        obs = dataset.observation(a)
        assert np.allclose(obs[:, 2], HEIGHT)
        np.testing.assert_allclose(obs[:, :2].mean(axis=0),
                                   dataset.pose(a)[:2, :3] @ np.append(
                                       shape.top_points()[:, :2].mean(axis=0), 0.0)
                                   + dataset.pose(a)[:2, 3])


def test_history_in_another_attempts_frame_still_points_at_the_centre_of_mass(dataset):
    config = int(np.flatnonzero(dataset.config_filled.sum(axis=1) == 1)[0])
    attempts = dataset.attempts_of(config)
    h = dataset.history(attempts[1:], frame_attempt=attempts[0])
    T = dataset.pose(attempts[0])
    com = T[:3, :3] @ dataset.config_com[config] + T[:3, 3]
    held = h["success"]
    assert held.any()
    mg = dataset.config_mass[config] * GRAVITY
    lever = np.column_stack([h["torque"][held, 1], -h["torque"][held, 0]]) / mg
    estimate = (h["position"][held, :2] + lever).mean(axis=0)
    assert np.linalg.norm(estimate - com[:2]) < 0.01
    np.testing.assert_allclose(h["force"][held, 2], -mg, atol=0.6)
