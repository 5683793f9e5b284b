"""Template classification of a scene on the real tiny store: ranking, executable grasps, one answer per path."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models_store.errors import InputError, StoreError
from models_store.store import Store
from tests.scenes import box_view
from workers.classify.service import classify_cloud, load_classifier, normals_at, score_poses, score_scene
from workers.resources import Resources
from workers.shared.execution import box_corners
from workers.shared.geometry import pose_to_matrix
from workers.shared.normals import estimate_normals
from workers.shared.observation import SceneObservation
from workers.shared.scene import segment_scene
from workers.tasks import run_handler

N = 24


@pytest.fixture(scope="module")
def model(tiny_store):
    return load_classifier(Store.open(tiny_store))


@pytest.fixture(scope="module")
def view():
    return box_view()


@pytest.fixture(scope="module")
def answer(model, view):
    return classify_cloud(model, *view, top_k=N * 16, max_candidates=N, frame_id="table")


def test_all_candidates_are_ranked_best_first(answer):
    scores = [g["score"] for g in answer["grasps"]]
    # side grasps low on the cube whose lower finger would be under the table are dropped
    assert 0 < len(scores) < N * 8 * 2 and answer["frame_id"] == "table"
    assert scores == sorted(scores, reverse=True)
    assert 0.0 <= min(scores) and max(scores) <= 1.0


def test_scores_are_the_standoff_forests_probabilities_calibrated(model, view):
    scored = score_scene(model, SceneObservation.checked(*view), max_candidates=N)
    for s, forest in enumerate(model.forests):
        mine = scored.standoff == s
        expected = forest.predict_proba(scored.features[scored.feature_row[mine]])[:, list(forest.classes_).index(1)]
        assert np.allclose(scored.forest_probability[mine], expected)
        assert np.allclose(scored.probability[mine], model.calibrations[s](expected))


def test_every_sampled_grasp_stops_with_the_open_hand_above_the_table(model, view):
    points, eye = view
    scored = score_scene(model, SceneObservation.checked(points, eye), max_candidates=N)
    scene = segment_scene(points, eye, 0)
    corners = box_corners(model.gripper.boxes())
    height = np.einsum("gij,cj->gci", scored.poses[:, :3, :3], corners) @ scene.table.normal \
        + (scored.poses[:, :3, 3] @ scene.table.normal + scene.table.offset)[:, None]
    assert height.min() >= model.table_clearance - 1e-9
    stopped = scored.depth < model.standoffs[scored.standoff] - 1e-9
    # a grasp the table stopped early has its lowest corner exactly at the clearance, and still
    # holds its surface point between the finger pads
    np.testing.assert_allclose(height[stopped].min(axis=1), model.table_clearance, atol=1e-9)
    assert np.all(scored.depth >= -model.gripper.finger_length / 2)


def test_grasps_are_executable_poses_near_the_box(model, answer):
    g = model.gripper
    for grasp in answer["grasps"][:20]:
        T = pose_to_matrix(grasp["pose"]["position"], grasp["pose"]["orientation"])
        P = pose_to_matrix(grasp["pregrasp"]["position"], grasp["pregrasp"]["orientation"])
        assert grasp["depth"] <= model.standoffs[grasp["standoff"]] + 1e-12
        back = grasp["depth"] + g.finger_length / 2 + g.pregrasp_clearance
        assert np.allclose(P[:3, 3], T[:3, 3] - back * T[:3, 2]) and np.allclose(P[:3, :3], T[:3, :3])
        assert np.linalg.norm(grasp["pose"]["orientation"]) == pytest.approx(1.0)
        assert np.all(np.abs(T[:3, 3] - [0, 0, 0.03]) <= 0.03 + 1e-3)  # TCP inside the 6 cm cube
        assert grasp["width"] == g.max_aperture and grasp["roll"] in range(8)


def test_normals_at_origins_equal_the_whole_cloud_fit(view):
    points, eye = view
    index = np.arange(0, len(points), 997)
    assert np.allclose(normals_at(points, index, eye), estimate_normals(points, eye)[index])


def pose_vector(grasp: dict) -> np.ndarray:
    return np.r_[grasp["pose"]["position"], grasp["pose"]["orientation"]]


def test_a_client_pose_scores_as_the_sampled_candidate_it_is(model, view, answer):
    top = answer["grasps"][:3]
    again = classify_cloud(model, *view, grasps=[g["pose"] for g in top], top_k=3)["grasps"]
    assert all(g["roll"] is None for g in again)
    for g in top:
        rescored = next(a for a in again if np.allclose(pose_vector(a), pose_vector(g), atol=1e-9))  # the pose comes back
        # its template sits where the approach axis first meets the surface: the sampled origin, or a
        # point within 5 mm of the axis where the estimated normal tilts near an edge
        assert rescored["score"] == pytest.approx(g["score"], abs=0.05)
        assert rescored["standoff"] == g["standoff"]


def test_same_request_same_answer_and_the_worker_handler_agrees(model, tiny_store, view):
    points, eye = view
    direct = classify_cloud(model, points, eye, top_k=5, max_candidates=10, frame_id="cam")
    request = {"points": points, "viewpoint": eye, "top_k": 5, "max_candidates": 10, "grasps": None, "frame_id": "cam"}
    via_worker = json.loads(run_handler("classify", Resources(Store.open(tiny_store)), request))
    assert json.loads(json.dumps(direct)) == via_worker
    assert classify_cloud(model, points, eye, top_k=5, max_candidates=10, frame_id="cam") == direct


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"top_k": 0}, "top_k"),
        ({"max_candidates": 0}, "max_candidates"),
        ({"grasps": []}, "grasps"),
        ({"grasps": [{"position": [0.02, 0, 0.03], "orientation": [0, 0, 0, 2.0]}]}, "grasps.0.orientation"),
    ],
)
def test_bad_arguments_name_their_field(model, view, kwargs, field):
    with pytest.raises(InputError) as err:
        classify_cloud(model, *view, **kwargs)
    assert err.value.field == field


def test_worker_reports_input_errors_as_results(tiny_store, view):
    points, _ = view
    request = {"points": points[:5], "viewpoint": [1.0, 0, 1.0], "top_k": 5, "max_candidates": 10, "grasps": None,
               "frame_id": ""}
    result = json.loads(run_handler("classify", Resources(Store.open(tiny_store)), request))
    assert result["error"]["type"] == "input_error" and result["error"]["field"] == "cloud"


def test_a_store_without_forests_is_a_store_error(tiny_store):
    store = Store.open(tiny_store)
    bare = Store(store.path, {**store.manifest, "models": {}})
    with pytest.raises(StoreError):
        load_classifier(bare)


def test_any_pose_is_scored_as_a_client_pose_and_one_meeting_no_surface_abstains(model, view, answer):
    top = answer["grasps"][:3]
    poses = np.stack([pose_to_matrix(g["pose"]["position"], g["pose"]["orientation"]) for g in top])
    away = poses[0].copy()
    away[:3, 3] += [2.0, 0.0, 0.0]  # two metres beside the box: its axis meets no observed point
    obs = SceneObservation.checked(*view, 0)
    got = score_poses(model, obs, np.concatenate([poses, away[None]]))
    client = classify_cloud(model, *view, grasps=[g["pose"] for g in top], top_k=3)["grasps"]
    by_pose = {tuple(np.round(pose_vector(g), 9)): g["score"] for g in client}
    np.testing.assert_allclose(got[:3], [by_pose[tuple(np.round(pose_vector(g), 9))] for g in top], atol=1e-12)
    assert np.isnan(got[3])
