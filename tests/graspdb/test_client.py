"""The client's request building and error messages (the live round trip is in tests/integration)."""
from __future__ import annotations

import base64

import numpy as np

from graspdb.client import Client, ServiceError, cloud


def test_arrays_travel_as_base64_float32():
    points = np.array([[0.0, 0.1, 0.2], [1.0, 2.0, 3.0]])
    body = cloud(points, frame_id="camera")
    assert body["frame_id"] == "camera"
    assert base64.b64decode(body["points_b64"]) == points.astype("<f4").tobytes()
    assert cloud("ab" * 16) == {"cloud_id": "ab" * 16, "frame_id": ""}


def test_affordance_request_lists_history_arrays():
    body = Client.affordance_request(np.zeros((2, 3)), history=[{"position": np.ones(3), "force": np.zeros(3),
                                                                 "torque": np.zeros(3), "success": True}],
                                     query_points=np.zeros((1, 3)))
    assert body["history"][0]["position"] == [1.0, 1.0, 1.0]
    assert body["query_points"] == [[0.0, 0.0, 0.0]]


def test_validation_errors_read_as_field_and_message():
    error = ServiceError(422, [{"loc": ["body", "object", "points_b64"], "msg": "malformed base64"}], "POST", "/v1/affordance")
    assert str(error) == "422 POST /v1/affordance: body.object.points_b64: malformed base64"
    assert error.status == 422


def test_classify_request_carries_the_viewpoint_and_only_the_options_given():
    body = Client.classify_request(np.zeros((4, 3)), np.array([0.0, -0.5, 0.6]), frame_id="camera", top_k=3)
    assert body["cloud"]["viewpoint"] == [0.0, -0.5, 0.6] and body["cloud"]["frame_id"] == "camera"
    assert body["top_k"] == 3 and "max_candidates" not in body and "grasps" not in body


def test_item_errors_map_to_the_endpoint_status():
    from graspdb.client import item_error

    assert item_error({"error": {"type": "input_error", "field": "cloud", "message": "no objects"}}).status == 422
    assert item_error({"error": {"type": "store_error", "message": "no forest"}}).status == 503
    assert item_error({"error": {"type": "internal_error", "message": "bug"}}).status == 500


def test_an_array_cloud_goes_as_the_binary_body_with_the_rest_in_the_query():
    import json

    from graspdb.client import binary_form

    points = np.array([[0.0, 0.1, 0.2], [1.0, 2.0, 3.0]])
    body, params = binary_form(Client.classify_request(points, [0.1, -0.5, 0.6], frame_id="camera", top_k=3))
    assert body == points.astype("<f4").tobytes()
    assert params["viewpoint"] == "0.1,-0.5,0.6" and params["frame_id"] == "camera"
    assert json.loads(params["request"]) == {"top_k": 3}
    assert binary_form(Client.classify_request("ab" * 16, [0.1, -0.5, 0.6])) is None  # an uploaded cloud: JSON

