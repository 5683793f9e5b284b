"""Synthetic depth sensor and stable poses against geometry with known answers."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import open3d as o3d
import pytest
import trimesh

from models_store.build.sensor import Camera, NoiseModel, render_view, render_views, sample_viewpoints
from models_store.errors import InputError
from workers.shared.resting import stable_poses

CAM = Camera()
IDEAL = NoiseModel.ideal()
HALF = 0.05  # half edge of the test cube, m
OBLIQUE_EYE = np.array([0.45, 0.25, 0.6])


def only(**components) -> NoiseModel:
    """A perfect sensor with just the named noise components switched on."""
    return dataclasses.replace(IDEAL, **components)


@pytest.fixture(scope="module")
def cube() -> trimesh.Trimesh:
    """A 0.1 m cube resting on the table, centred on the origin."""
    m = trimesh.creation.box((2 * HALF, 2 * HALF, 2 * HALF))
    m.apply_translation((0.0, 0.0, HALF))
    return m


def cube_distance(points: np.ndarray, cube: trimesh.Trimesh) -> np.ndarray:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(cube.vertices.astype(np.float32)),
        o3d.core.Tensor(cube.faces.astype(np.uint32)),
    )
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def pixel_ray(T: np.ndarray, row: int, col: int) -> tuple[np.ndarray, np.ndarray]:
    """Ray of a pixel centre computed from the pin-hole model, unit optical-axis component."""
    d_cam = np.array([(col - CAM.cx) / CAM.fx, (row - CAM.cy) / CAM.fy, 1.0])
    return T[:3, 3], T[:3, :3] @ d_cam


def neighbour_pairs(depth: np.ndarray):
    """(a, b) views of every 8-neighbour pixel pair of an image."""
    h, w = depth.shape
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        sa = slice(0, h - dr), slice(max(0, -dc), w - max(0, dc))
        sb = slice(dr, h), slice(max(0, dc), w - max(0, -dc))
        yield depth[sa], depth[sb]


# --------------------------------------------------------------------------- camera


def test_look_at_puts_target_on_optical_axis_with_up_upwards():
    eye, target = np.array([0.7, -0.3, 0.5]), np.array([0.0, 0.0, 0.05])
    T = Camera.look_at(eye, target)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    u, v, z = CAM.project(np.array([target, target + [0, 0, 0.1], target + 0.1 * R[:, 0]]), T)
    assert u[0] == pytest.approx(CAM.cx) and v[0] == pytest.approx(CAM.cy)
    assert z[0] == pytest.approx(np.linalg.norm(target - eye))
    assert v[1] < CAM.cy  # table +z appears up in the image (+y is down)
    assert u[2] > CAM.cx and R[2, 0] == pytest.approx(0.0)  # +x right and horizontal


def test_look_at_straight_down_is_a_valid_frame():
    T = Camera.look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_rays_have_unit_optical_axis_component():
    T = Camera.look_at(OBLIQUE_EYE, [0.0, 0.0, 0.05])
    rays = CAM.rays(T)
    assert rays.shape == (480, 640, 6) and rays.dtype == np.float32
    np.testing.assert_allclose(rays[..., 3:] @ T[:3, 2], 1.0, atol=1e-6)
    np.testing.assert_allclose(rays[17, 301, 3:], pixel_ray(T, 17, 301)[1], atol=1e-6)


# --------------------------------------------------------------------------- geometry of a view


def test_top_face_centre_depth_equals_ray_plane_distance(cube):
    target = np.array([0.0, 0.0, 2 * HALF])
    T = Camera.look_at(OBLIQUE_EYE, target)
    u, v, _ = CAM.project(target[None], T)
    row, col = int(round(v[0])), int(round(u[0]))
    o, d = pixel_ray(T, row, col)
    t = (2 * HALF - o[2]) / d[2]  # ray meets the top face z = 0.1; t is the optical depth
    assert np.all(np.abs((o + t * d)[:2]) < HALF)

    exact = render_view(cube, OBLIQUE_EYE, target, np.random.default_rng(0), noise=IDEAL)
    assert abs(exact.depth[row, col] - t) < 1e-4

    noise = NoiseModel()
    noisy = render_view(cube, OBLIQUE_EYE, target, np.random.default_rng(0), noise=noise)
    step = t**2 / (CAM.fx * noise.baseline * noise.disparity_subpixel)
    sigma = noise.axial_sigma(t, np.radians(60.0)) + noise.correlated_sigma
    assert abs(noisy.depth[row, col] - t) < 4 * sigma + step + 1e-3  # + 1 px of slope (jitter)


def test_noiseless_points_lie_on_the_true_surfaces(cube):
    view = render_view(cube, OBLIQUE_EYE, [0, 0, HALF], np.random.default_rng(1), noise=IDEAL)
    on_cube = view.points[view.object_mask]
    on_table = view.points[~view.object_mask]
    assert len(on_cube) > 1000 and len(on_table) > 10000
    assert cube_distance(on_cube, cube).max() < 1e-5
    assert np.abs(on_table[:, 2]).max() < 1e-5
    normals = view.normals_true
    np.testing.assert_allclose(normals[~view.object_mask], [[0, 0, 1]] * len(on_table), atol=1e-6)
    # Cube points carry one of the six axis-aligned face normals.
    np.testing.assert_allclose(np.abs(normals[view.object_mask]).max(axis=1), 1.0, atol=1e-6)


def test_object_mask_is_true_exactly_for_points_on_the_cube(cube):
    view = render_view(cube, OBLIQUE_EYE, [0, 0, HALF], np.random.default_rng(2), noise=IDEAL)
    footprint = np.abs(view.points[:, :2]).max(axis=1)
    m = view.object_mask
    assert np.all(footprint[m] <= HALF + 1e-5) and np.all(view.points[m, 2] >= -1e-6)
    assert np.all(footprint[~m] >= HALF - 1e-5) and np.all(np.abs(view.points[~m, 2]) < 1e-5)
    # A visible table point can touch the cube only along its base edge.
    assert np.all(cube_distance(view.points[~m], cube)[view.points[~m, 2] > 1e-4] > 1e-5)


def test_cloud_is_organised_by_pixels(cube):
    view = render_view(cube, OBLIQUE_EYE, [0, 0, HALF], np.random.default_rng(3), noise=IDEAL)
    u, v, z = CAM.project(view.points.astype(np.float64), view.extrinsics)
    rows, cols = view.pixels.T
    np.testing.assert_allclose(u, cols, atol=1e-3)
    np.testing.assert_allclose(v, rows, atol=1e-3)
    np.testing.assert_allclose(z, view.depth[rows, cols], atol=1e-5)
    assert np.isfinite(view.depth).sum() >= len(view.points)


def test_crop_is_a_cylinder_around_the_object_and_roi_loses_no_point(cube):
    view = render_view(
        cube, OBLIQUE_EYE, [0, 0, HALF], np.random.default_rng(4), noise=IDEAL, crop_radius=0.2
    )
    r = np.linalg.norm(view.points[:, :2], axis=1)
    assert r.max() <= 0.2 + 1e-6 and r.max() > 0.19
    # Full-frame reference cast: the region of interest must contain every point in the crop.
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(cube.vertices.astype(np.float32)),
                        o3d.core.Tensor(cube.faces.astype(np.uint32)))
    h = 0.75
    scene.add_triangles(
        o3d.core.Tensor(np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], np.float32)),
        o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)),
    )
    rays = CAM.rays(view.extrinsics)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    p = rays[..., :3] + t[..., None] * rays[..., 3:]
    inside = np.isfinite(t) & (np.linalg.norm(p[..., :2], axis=-1) <= 0.2) & (p[..., 2] >= -0.01)
    assert inside.sum() == len(view.points)


# --------------------------------------------------------------------------- noise components


def test_axial_noise_std_over_flat_table_matches_nguyen_model(cube):
    noise = only(axial_a=0.0012, axial_b=0.0019, axial_angle_coeff=0.0001)
    view = render_view(cube, [0, 0, 1.0], [0, 0, 0], np.random.default_rng(5), noise=noise)
    rows, cols = view.pixels[~view.object_mask].T
    residual = view.depth[rows, cols].astype(np.float64) - 1.0  # the table is 1.0 m away
    assert len(residual) > 50000
    expected = noise.axial_sigma(1.0, 0.0)
    assert expected == pytest.approx(0.0012 + 0.0019 * 0.6**2)
    assert residual.std() == pytest.approx(expected, rel=0.2)
    assert abs(residual.mean()) < 1e-4


def test_quantisation_gives_discrete_disparity_levels(cube):
    noise = only(quantise=True)
    args = (cube, OBLIQUE_EYE, [0, 0, HALF])
    q = render_view(*args, np.random.default_rng(6), noise=noise)
    exact = render_view(*args, np.random.default_rng(6), noise=IDEAL)
    fb = CAM.fx * noise.baseline
    z_q = q.depth[tuple(exact.pixels.T)].astype(np.float64)
    z = exact.depth[tuple(exact.pixels.T)].astype(np.float64)
    levels = 8 * fb / z_q
    np.testing.assert_allclose(levels, np.round(levels), atol=2e-3)
    assert len(np.unique(np.round(levels))) < len(z_q) / 50
    # Rounding the disparity moves it by <= 1/16 px, so the depth by <= z² / (16 f b).
    assert np.all(np.abs(z_q - z) <= z**2 / (16 * fb) * 1.01 + 1e-6)
    assert np.abs(z_q - z).max() > 0.5 * (z**2 / (16 * fb)).min()


def test_grazing_dropout_ramp_is_linear_between_its_angles():
    noise = NoiseModel(grazing_start_deg=70.0, grazing_full_deg=80.0)
    p = noise.grazing_drop_probability(np.radians([10.0, 70.0, 75.0, 80.0, 85.0]))
    np.testing.assert_allclose(p, [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-12)


def test_grazing_dropout_removes_faces_seen_beyond_80_degrees(cube):
    eye, target = np.array([0.6, 0.14, 0.4]), np.array([0.0, 0.0, HALF])
    exact = render_view(cube, eye, target, np.random.default_rng(7), noise=IDEAL)
    noisy = render_view(cube, eye, target, np.random.default_rng(7),
                        noise=only(grazing_start_deg=75.0, grazing_full_deg=80.0))

    def face(view, axis):  # points of the cube face with outward normal +axis
        return view.object_mask & (view.normals_true[:, axis] > 0.99)

    side = face(exact, 1)  # +y face, seen almost edge-on
    to_eye = eye - exact.points[side]
    cos = to_eye[:, 1] / np.linalg.norm(to_eye, axis=1)
    assert side.sum() > 50 and np.degrees(np.arccos(cos)).min() > 80.0
    assert face(noisy, 1).sum() == 0
    assert face(noisy, 0).sum() == face(exact, 0).sum()  # +x face, seen at ~15°, all kept


def test_edge_dropout_clears_every_depth_discontinuity(cube):
    args = (cube, OBLIQUE_EYE, [0, 0, HALF])
    exact = render_view(*args, np.random.default_rng(8), noise=IDEAL)
    cleared = render_view(*args, np.random.default_rng(8), noise=only(edge_dropout_prob=1.0))
    half = render_view(*args, np.random.default_rng(8), noise=only(edge_dropout_prob=0.5))
    lost = len(exact.points) - len(cleared.points)
    assert lost > 500  # the cube's silhouette
    ideal_depth = np.where(np.isfinite(exact.depth), exact.depth, np.inf)
    kept = np.zeros(exact.depth.shape, dtype=bool)  # pixels of the cropped cloud
    kept[tuple(cleared.pixels.T)] = True
    for (a, b), (ka, kb) in zip(neighbour_pairs(ideal_depth), neighbour_pairs(kept)):
        with np.errstate(invalid="ignore"):
            jump = ~(np.abs(a - b) <= 0.02 * np.minimum(a, b))
        assert not np.any(jump & (ka | kb))
    assert (len(exact.points) - len(half.points)) / lost == pytest.approx(0.5, abs=0.1)


def test_projector_shadow_removes_the_band_the_projector_cannot_see(cube):
    noise = only(projector_shadow=True)
    exact = render_view(cube, [0, 0, 1.0], [0, 0, 0], np.random.default_rng(9), noise=IDEAL)
    shaded = render_view(cube, [0, 0, 1.0], [0, 0, 0], np.random.default_rng(9), noise=noise)
    T = exact.extrinsics
    projector = T[:3, 3] + noise.baseline * T[:3, 0]
    near = ~exact.object_mask & (np.abs(exact.points[:, :2]).max(axis=1) < 0.1)
    table = exact.points[near].astype(np.float64)
    # A table point is in shadow iff its segment to the projector passes through the cube:
    # below the cube's top (h <= 0.1) the segment point must fall inside the footprint.
    h = np.linspace(0.0, 2 * HALF, 201)[:, None, None]
    seg = table[None, :, :2] + h / projector[2] * (projector[:2] - table[None, :, :2])
    margin = np.abs(seg).max(axis=2).min(axis=0) - HALF  # < 0: blocked
    removed = np.isnan(shaded.depth[tuple(exact.pixels[near].T)])
    band = margin < -5e-4
    assert band.sum() > 150  # ~8 mm × 0.1 m of table beside the cube: 4 px × 52 px
    assert np.all(removed[band])
    assert not np.any(removed[margin > 5e-4])
    # The projector sees every visible cube face from here: the cube loses nothing.
    np.testing.assert_array_equal(shaded.points[shaded.object_mask],
                                  exact.points[exact.object_mask])


def test_lateral_jitter_moves_points_only_at_silhouettes(cube):
    args = (cube, [0, 0, 1.0], [0, 0, 0])
    exact = render_view(*args, np.random.default_rng(10), noise=IDEAL)
    jit = render_view(*args, np.random.default_rng(10), noise=only(lateral_sigma_px=0.5))
    np.testing.assert_array_equal(jit.pixels, exact.pixels)
    moved = np.abs(jit.depth - exact.depth)[tuple(exact.pixels.T)] > 1e-6
    # From straight above, top face and table are each at one depth: only pixels next to the
    # cube's outline can report the other surface.
    rows, cols = exact.pixels[moved].T
    u, v, _ = CAM.project(np.array([[HALF, HALF, 2 * HALF], [-HALF, -HALF, 2 * HALF]]),
                          exact.extrinsics)
    near_outline = (np.minimum(np.abs(cols[:, None] - u), np.abs(rows[:, None] - v)) < 3).any(1)
    assert moved.sum() > 50 and np.all(near_outline)


def test_correlated_noise_is_smooth_with_the_set_amplitude(cube):
    noise = only(correlated_sigma=0.001)
    residuals, neighbour_steps = [], []
    for seed in range(12):
        view = render_view(cube, [0, 0, 1.0], [0, 0, 0], np.random.default_rng(seed), noise=noise)
        residual = view.depth - 1.0
        residual[view.pixels[view.object_mask][:, 0], view.pixels[view.object_mask][:, 1]] = np.nan
        residuals.append(residual[np.isfinite(residual)])
        steps = np.diff(residual, axis=1)
        neighbour_steps.append(steps[np.isfinite(steps)])
    pooled = np.concatenate(residuals)
    assert pooled.std() == pytest.approx(0.001, rel=0.25)
    assert np.concatenate(neighbour_steps).std() < 0.1 * pooled.std()  # white noise: √2 ×


def test_max_range_drops_far_returns(cube):
    view = render_view(cube, [0, 0, 1.0], [0, 0, 0], np.random.default_rng(11),
                       noise=dataclasses.replace(IDEAL, max_range=0.95))
    assert np.all(view.object_mask) and len(view.points) > 1000  # the table at 1.0 m is gone


def test_same_seed_gives_identical_views_and_another_seed_does_not(cube):
    args = (cube, OBLIQUE_EYE, [0, 0, HALF])
    a = render_view(*args, np.random.default_rng(12))
    b = render_view(*args, np.random.default_rng(12))
    c = render_view(*args, np.random.default_rng(13))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_array_equal(a.depth, b.depth)  # NaN == NaN here
    assert a.points.shape != c.points.shape or not np.array_equal(a.points, c.points)


def test_noise_model_parameters_round_trip_through_json():
    noise = NoiseModel(correlated_cells_px=(96, 48))
    d = json.loads(json.dumps(noise.to_dict()))
    d["correlated_cells_px"] = tuple(d["correlated_cells_px"])
    assert NoiseModel(**d) == noise
    assert {"axial_a", "axial_b", "baseline", "disparity_subpixel", "grazing_full_deg",
            "edge_dropout_prob", "max_range"} <= set(d)


def test_bad_noise_parameter_is_named():
    with pytest.raises(InputError, match="noise.axial_b"):
        NoiseModel(axial_b=-1.0)
    with pytest.raises(InputError, match="noise.edge_dropout_prob"):
        NoiseModel(edge_dropout_prob=1.5)


# --------------------------------------------------------------------------- stable poses


def placed(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    m = mesh.copy()
    m.apply_transform(T)
    return m


def test_box_rests_most_probably_on_its_largest_face():
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    poses = stable_poses(box, 6, np.random.default_rng(0))
    probs = np.array([p for _, p in poses])
    assert probs.sum() == pytest.approx(1.0) and np.all(np.diff(probs) <= 0)
    heights = []
    for T, _ in poses:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        m = placed(box, T)
        assert abs(m.bounds[0, 2]) < 1e-6
        np.testing.assert_allclose(m.center_mass[:2], 0.0, atol=1e-9)
        heights.append(m.extents[2])
    heights = np.array(heights)
    assert heights[0] == pytest.approx(0.05)
    assert probs[np.isclose(heights, 0.05)].sum() > probs[~np.isclose(heights, 0.05)].sum()


def test_sphere_and_cylinder_each_have_a_resting_pose():
    for mesh in (trimesh.creation.icosphere(subdivisions=3, radius=0.04),
                 trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)):
        poses = stable_poses(mesh, 4, np.random.default_rng(1))
        assert 1 <= len(poses) <= 4
        for T, _ in poses:
            assert abs(placed(mesh, T).bounds[0, 2]) < 1e-6


def test_finely_tessellated_object_poses_come_from_the_decimated_hull():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    poses = stable_poses(sphere, 3, np.random.default_rng(2), max_hull_faces=100)
    assert len(poses) == 3
    assert abs(placed(sphere, poses[0][0]).bounds[0, 2]) < 1e-6


def test_stable_poses_are_deterministic_for_a_seed():
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)
    a = stable_poses(mesh, 3, np.random.default_rng(5))
    b = stable_poses(mesh, 3, np.random.default_rng(5))
    c = stable_poses(mesh, 3, np.random.default_rng(6))
    for (Ta, pa), (Tb, pb) in zip(a, b):
        np.testing.assert_array_equal(Ta, Tb)
        assert pa == pb
    assert not np.allclose(a[0][0], c[0][0])  # another yaw


def test_open_mesh_falls_back_to_the_identity_orientation():
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box.update_faces(np.arange(len(box.faces)) > 1)  # remove one side: not a volume
    poses = stable_poses(box, 4, np.random.default_rng(3))
    assert len(poses) == 1 and poses[0][1] == 1.0
    T = poses[0][0]
    np.testing.assert_allclose(T[2, :3], [0, 0, 1], atol=1e-12)  # only a yaw
    assert abs(placed(box, T).bounds[0, 2]) < 1e-12


# --------------------------------------------------------------------------- viewpoints, batches


def test_viewpoints_respect_distance_and_elevation_and_surround_the_target():
    target = np.array([0.1, -0.2, 0.05])
    n = 24
    eyes = sample_viewpoints(n, np.random.default_rng(0), target=target)
    rel = eyes - target
    dist = np.linalg.norm(rel, axis=1)
    elevation = np.degrees(np.arcsin(rel[:, 2] / dist))
    assert np.all((dist >= 0.5) & (dist <= 1.2))
    assert np.all((elevation >= 20.0) & (elevation <= 70.0))
    azimuth = np.sort(np.arctan2(rel[:, 1], rel[:, 0]))
    gaps = np.diff(np.concatenate([azimuth, azimuth[:1] + 2 * np.pi]))
    assert gaps.max() < 2 * (2 * np.pi / n)  # stratified: one per sector


def test_bad_viewpoint_ranges_are_refused():
    with pytest.raises(InputError, match="elevation_deg"):
        sample_viewpoints(3, np.random.default_rng(0), target=np.zeros(3), elevation_deg=(50, 20))
    with pytest.raises(InputError, match="viewpoint"):
        render_view(trimesh.creation.box((0.1, 0.1, 0.1)), [0, 0, 0], [0, 0, 0],
                    np.random.default_rng(0))


def test_render_views_covers_every_pose_and_viewpoint():
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    out = render_views(box, 2, 3, np.random.default_rng(0))
    assert [i for i, _, _ in out] == [0, 0, 0, 1, 1, 1]
    for i, T, view in out:
        m = placed(box, T)
        obj = view.points[view.object_mask]
        assert len(obj) > 200
        lo, hi = m.bounds
        assert np.all((obj >= lo - 0.02) & (obj <= hi + 0.02))
        d = np.linalg.norm(view.viewpoint - m.bounds.mean(axis=0))
        assert 0.5 - 1e-9 <= d <= 1.2 + 1e-9
