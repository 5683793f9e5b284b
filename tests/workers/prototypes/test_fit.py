"""The prototype fit ([Detry13] eq. 6–7) on a synthetic box with a known pose, its score from both sides, and its refusals."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from models_store.errors import InputError
from tests.scenes import observe
from workers.prototypes.fit import FitParams, Objective, objective, prepare_snapshot, reachability
from workers.prototypes.model import PrototypeDictionary, PrototypeModel
from workers.prototypes.parts import PartParams, cut_parts, default_rois, in_box, sample_surface
from workers.prototypes.service import fit_cloud
from workers.prototypes.similarity import SimilarityParams, density
from workers.shared.geometry import compose, invert, pose_to_matrix, transform_points
from workers.shared.gripper import Gripper
from workers.shared.observation import SceneObservation

EXTENTS = (0.04, 0.06, 0.08)
EYE = np.array([0.45, 0.25, 0.45])
#: The box's pose on the table: turned 30° about z, off the origin.
T_TABLE_BOX = compose(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [0.02, -0.01, EXTENTS[2] / 2])
#: The taught grasp, box frame: from the top, closing across the 4 cm side, TCP 8 mm below the top.
T_BOX_HAND = compose(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, EXTENTS[2] / 2 - 0.008])


def box_prototype(extents=EXTENTS, seed: int = 0) -> tuple[PrototypeModel, np.ndarray]:
    """A one-prototype model cut from a box by the long ROI, and the true T_box_part."""
    gripper = Gripper()
    rng = np.random.default_rng(seed)
    points, normals = sample_surface(trimesh.creation.box(extents=extents), PartParams().spacing, rng)
    part = cut_parts(0, points, normals, T_BOX_HAND, default_rois(gripper)[2:], PartParams(), rng)[0]
    centroid = part.points.mean(axis=0)
    T_part_hand = compose(np.eye(3), -centroid)
    sim = SimilarityParams()
    d = PrototypeDictionary(
        ids=["box/0"], preshape_names=["standoff-0.008"], preshape=np.array([0]), roi=np.array([2]),
        standoff=np.array([0.008]), points=part.points - centroid, normals=part.normals,
        offsets=np.array([0, len(part.points)]), T_part_hand=T_part_hand[None], hand_boxes=gripper.boxes()[None],
        roi_box=default_rois(gripper)[2:], self_overlap=np.array([density(part.points, sim, rng).self_overlap]),
        cluster_size=np.array([1]), members=[[0]], info={"examples": {"row": [0]}, "standoff_index": [0]})
    return PrototypeModel(d, gripper, sim, PartParams().min_points, 0.003), T_BOX_HAND @ invert(T_part_hand)


def box_scene(extents=EXTENTS, T_table_box=T_TABLE_BOX) -> np.ndarray:
    box = trimesh.creation.box(extents=extents)
    box.apply_transform(T_table_box)
    table = trimesh.Trimesh(vertices=[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
                            faces=[[0, 1, 2], [0, 2, 3]])
    return observe([box, table], EYE, T_table_box[:3, 3], pixels=200)


@pytest.fixture(scope="module")
def model_and_truth():
    return box_prototype()


@pytest.fixture(scope="module")
def scene():
    return box_scene()


def test_the_fit_recovers_the_known_pose_of_the_box_and_its_grasp(model_and_truth, scene):
    model, T_box_part = model_and_truth
    answer = fit_cloud(model, scene, EYE, top_k=1, frame_id="table")
    assert answer["frame_id"] == "table" and len(answer["fits"]) == 1
    fit = answer["fits"][0]
    assert 0.5 < fit["score"] <= 1.0
    T_fit = pose_to_matrix(fit["fitted_pose"]["position"], fit["fitted_pose"]["orientation"])
    points, _ = model.dictionary.part(0)
    placed = transform_points(T_fit, points)
    truth = transform_points(T_TABLE_BOX @ T_box_part, points)
    # the box is symmetric under a half turn about its axis: compare the placed surfaces, not the frames
    from scipy.spatial import cKDTree
    assert np.median(cKDTree(truth).query(placed)[0]) < 0.005  # within σ: the score is flat inside the kernel
    hand = pose_to_matrix(fit["grasp"]["pose"]["position"], fit["grasp"]["pose"]["orientation"])
    true_hand = T_TABLE_BOX @ T_BOX_HAND
    assert np.linalg.norm(hand[:3, 3] - true_hand[:3, 3]) < 0.008
    assert np.degrees(np.arccos(np.clip(hand[:3, 2] @ true_hand[:3, 2], -1, 1))) < 12.0
    assert fit["grasp"]["width"] == model.gripper.max_aperture and fit["grasp"]["standoff"] == 0
    pre = np.array(fit["grasp"]["pregrasp"]["position"])
    assert fit["grasp"]["depth"] == pytest.approx(0.008)  # a top grasp: the table never stops it
    assert fit["grasp"]["forest_probability"] is None and fit["grasp"]["roll"] is None
    assert np.allclose(pre, hand[:3, 3] - model.gripper.approach_distance(0.008) * hand[:3, 2])


def test_one_seed_gives_one_answer(model_and_truth, scene):
    model, _ = model_and_truth
    assert fit_cloud(model, scene, EYE, seed=3) == fit_cloud(model, scene, EYE, seed=3)


def test_the_fitted_hand_holds_no_observed_point_and_stays_above_the_table(model_and_truth, scene):
    model, _ = model_and_truth
    fit = fit_cloud(model, scene, EYE, top_k=1)["fits"][0]
    hand = pose_to_matrix(fit["grasp"]["pose"]["position"], fit["grasp"]["pose"]["orientation"])
    local = transform_points(invert(hand), scene[scene[:, 2] > 0.008])
    for box in model.gripper.boxes():
        assert not in_box(local, box).any()
    corners = transform_points(hand, model.gripper.boxes().reshape(-1, 3))
    assert corners[:, 2].min() > 0.0


def test_approaching_only_from_below_leaves_no_fit_and_says_why(model_and_truth, scene):
    model, _ = model_and_truth
    # straight up from below with the TCP under 7 cm: the swept palm always reaches into the table
    answer = fit_cloud(model, scene, EYE, approach_cone={"axis": [0, 0, 1], "max_angle_deg": 5},
                       workspace={"min": [-1, -1, 0], "max": [1, 1, 0.07]})
    assert answer["fits"] == [] and "no collision-free pose" in answer["reason"]


def test_the_workspace_restricts_the_grasp(model_and_truth, scene):
    model, _ = model_and_truth
    box = {"min": [-0.2, -0.2, 0.0], "max": [0.2, 0.2, 0.05]}  # TCP at most 5 cm high: no top grasp
    for fit in fit_cloud(model, scene, EYE, workspace=box, top_k=5)["fits"]:
        assert fit["grasp"]["pose"]["position"][2] <= 0.05


@pytest.mark.parametrize("kwargs, field", [
    ({"workspace": {"min": [1.0, 1.0, 1.0], "max": [2.0, 2.0, 2.0]}}, "workspace"),
    ({"workspace": {"min": [0.1, 0.0, 0.0], "max": [0.0, 1.0, 1.0]}}, "workspace"),
    ({"approach_cone": {"axis": [0, 0, 0], "max_angle_deg": 45}}, "approach_cone.axis"),
    ({"top_k": 0}, "top_k"),
])
def test_bad_reachability_is_refused_naming_the_field(model_and_truth, scene, kwargs, field):
    model, _ = model_and_truth
    with pytest.raises(InputError) as info:
        fit_cloud(model, scene, EYE, **kwargs)
    assert info.value.field == field


def test_a_cloud_below_its_table_plane_is_refused(model_and_truth, scene):
    model, _ = model_and_truth
    flipped = scene.copy()
    flipped[:, 2] = np.where(flipped[:, 2] > 0.004, -flipped[:, 2], flipped[:, 2])
    with pytest.raises(InputError) as info:
        fit_cloud(model, flipped, EYE)
    assert info.value.field == "cloud" and "below the table plane" in info.value.message


def test_an_object_with_fewer_points_than_a_part_needs_is_refused(model_and_truth, scene):
    model, _ = model_and_truth
    greedy = PrototypeModel(model.dictionary, model.gripper, model.similarity, 10**6, model.table_clearance)
    with pytest.raises(InputError) as info:
        fit_cloud(greedy, scene, EYE)
    assert info.value.field == "cloud" and "object points" in info.value.message


def snapshot_objective(model, points, params=FitParams()) -> Objective:
    snap = prepare_snapshot(SceneObservation.checked(points, EYE), min_points=30)
    return objective(model, [0], snap, reachability(snap.table, None, None), params, np.random.default_rng(0))


def test_the_score_is_how_well_the_scene_supports_the_prototype_where_it_should_be_seen(model_and_truth, scene):
    """At the true pose nearly every visible prototype point has an observed point under it; shifted, few do."""
    model, T_box_part = model_and_truth
    obj = snapshot_objective(model, scene)
    true = T_TABLE_BOX @ T_box_part
    shifted = true.copy()
    shifted[:3, 3] += 0.02 * true[:3, 0]  # 2 cm along the closing axis: half the part off the box
    k = np.zeros(2, dtype=np.int64)
    at_truth, off = obj.support(np.stack([true, shifted]), k)
    assert at_truth > 0.85 and off < at_truth - 0.2
    _, seen = obj.visible(true[None], k[:1])
    assert 0.2 < seen.mean() < 0.9  # the back of the part (facing away, or behind the box) is not asked for
    explained = obj.explained(true[None], k[:1])[0]
    assert obj(true[None], k[:1])[0] == pytest.approx(at_truth * explained)  # collision-free and reachable: R = 1


def test_the_scene_side_is_how_well_the_prototype_explains_the_scene_its_roi_cuts(model_and_truth, scene):
    """At the true pose the prototype explains the box's observed surface inside its ROI; a second box standing
    inside the ROI is surface the prototype does not have, while the prototype's own points stay supported."""
    model, T_box_part = model_and_truth
    true = (T_TABLE_BOX @ T_box_part)[None]
    k = np.zeros(1, dtype=np.int64)
    alone = snapshot_objective(model, scene)
    beside = compose(T_TABLE_BOX[:3, :3], T_TABLE_BOX[:3, :3] @ [0.0, 0.055, 0.0] + [0.02, -0.01, 0.04])
    boxes = [trimesh.creation.box(extents=EXTENTS), trimesh.creation.box(extents=(0.04, 0.03, 0.08))]
    boxes[0].apply_transform(T_TABLE_BOX)
    boxes[1].apply_transform(beside)
    table = trimesh.Trimesh(vertices=[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
                            faces=[[0, 1, 2], [0, 2, 3]])
    crowded = snapshot_objective(model, observe([*boxes, table], EYE, T_TABLE_BOX[:3, 3], pixels=200))
    assert alone.explained(true, k)[0] > 0.75
    assert crowded.explained(true, k)[0] < alone.explained(true, k)[0] - 0.1
    assert crowded.support(true, k)[0] == pytest.approx(alone.support(true, k)[0], abs=0.05)


def test_the_kernel_grid_reads_the_kernel_of_the_cell_a_point_falls_in(model_and_truth):
    """At cell centres the grid holds the exact kernel to the nearest part point; beyond the grid, its edge cell."""
    from scipy.spatial import cKDTree

    model, _ = model_and_truth
    grid, d, sim = model.kernel_grid, model.dictionary, model.similarity
    rng = np.random.default_rng(3)
    cells = rng.integers(0, grid.values.shape[1:], size=(200, 3))
    centres = grid.lo + (cells + 0.5) * grid.cell
    values = grid.lookup(np.zeros(200, dtype=np.int64), *centres.T)
    part, _ = d.part(0)
    T_hand_part = invert(d.T_part_hand[0])
    distance, _ = cKDTree(transform_points(T_hand_part, part)).query(centres)
    exact = np.where(distance <= sim.cutoff * sim.kernel_sigma, np.exp(-0.5 * (distance / sim.kernel_sigma) ** 2), 0)
    assert values == pytest.approx(exact, abs=1e-6) and values.max() > 0.9
    far = grid.lookup(np.zeros(1, dtype=np.int64), *(centres[:1] + [10.0, 0, 0]).T)
    edge = cells[:1].copy()
    edge[0, 0] = grid.values.shape[1] - 1
    assert far[0] == grid.values[0, edge[0, 0], edge[0, 1], edge[0, 2]]


def test_a_prototype_overhanging_a_shorter_box_loses_the_surface_the_sensor_should_have_seen(model_and_truth):
    """Fig. 5g: the tall box's prototype standing where a short box stands — its top 3 cm is in free space the
    sensor saw through."""
    model, T_box_part = model_and_truth
    short = (0.04, 0.06, 0.05)
    T_short = compose(T_TABLE_BOX[:3, :3], [0.02, -0.01, 0.025])
    obj = snapshot_objective(model, box_scene(short, T_short))
    tall = snapshot_objective(model, box_scene())
    standing = T_short @ compose(np.eye(3), [0, 0, EXTENTS[2] / 2 - short[2] / 2]) @ T_box_part
    on_short = obj.support(standing[None], np.zeros(1, dtype=np.int64))[0]
    on_tall = tall.support((T_TABLE_BOX @ T_box_part)[None], np.zeros(1, dtype=np.int64))[0]
    assert on_tall > 0.85 and on_short < on_tall - 0.15


def test_too_few_visible_points_score_zero(model_and_truth, scene):
    model, T_box_part = model_and_truth
    obj = snapshot_objective(model, scene, FitParams(min_visible=10**6))
    assert obj.support((T_TABLE_BOX @ T_box_part)[None], np.zeros(1, dtype=np.int64))[0] == 0.0


def test_the_returned_grasp_is_where_the_guarded_approach_stops_above_the_table(model_and_truth, scene):
    model, T_box_part = model_and_truth
    obj = snapshot_objective(model, scene)
    snap = obj.snapshot
    sunk = T_TABLE_BOX @ T_box_part
    sunk[:3, 3] += [0.0, 0.0, -0.06]  # the taught top grasp 6 cm lower: the fingers would reach into the table
    stop = obj.stops(sunk[None], np.zeros(1, dtype=np.int64))
    corners = transform_points(stop.poses[0], model.gripper.boxes().reshape(-1, 3))
    height = corners @ snap.table.normal + snap.table.offset
    assert height.min() == pytest.approx(model.table_clearance, abs=1e-6)
    assert stop.depth[0] < 0.008 and np.allclose(stop.poses[0][:3, :3], (sunk @ obj.T_part_hand[0])[:3, :3])


def test_each_fit_reports_the_eq7_score_of_its_pose_and_the_old_budget_finds_no_better(model_and_truth, scene):
    """The annealer skips the scene side and the collision test where the factors so far are rejected; the pose it
    returns still scores what it says, and over five seeds its median comes within 5 % of the true pose's score."""
    from workers.prototypes.fit import OLD_BUDGET, anneal

    model, T_box_part = model_and_truth
    obj = snapshot_objective(model, scene)
    k = np.zeros(1, dtype=np.int64)
    new = [anneal(obj, FitParams(), np.random.default_rng(seed))[0] for seed in range(5)]
    assert obj(new[0].T_cloud_part[None], k)[0] == pytest.approx(new[0].score)
    old = [anneal(obj, FitParams(**OLD_BUDGET), np.random.default_rng(seed))[0].score for seed in range(5)]
    truth = obj((T_TABLE_BOX @ T_box_part)[None], k)[0]
    median = np.median([fit.score for fit in new])
    assert median > 0.95 * truth > 0.6 and median >= np.median(old) - 0.02
    assert new[0].evaluations == 2 * (16 + 600 + 20)
