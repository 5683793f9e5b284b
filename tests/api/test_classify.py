"""POST /v1/grasps/classify and /v1/shapes/retrieve: validation names the field; valid requests are queued."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points

POINTS = np.random.default_rng(0).uniform(-0.1, 0.1, size=(50, 3))
CLOUD = {"points_b64": encode_b64_points(POINTS), "viewpoint": [0.6, 0.2, 0.5], "frame_id": "camera"}
POSE = {"position": [0.02, 0.0, 0.03], "orientation": [0.0, 0.0, 0.0, 1.0]}
PATHS = {"classify": "/v1/grasps/classify", "retrieve": "/v1/shapes/retrieve"}


def locs(response) -> list[list]:
    return [e["loc"] for e in response.json()["detail"]]


@pytest.mark.parametrize("kind", PATHS)
def test_valid_request_without_worker_is_202_of_its_kind(client, kind):
    response = client.post(PATHS[kind], json={"cloud": CLOUD}, params={"wait": 0})
    assert response.status_code == 202, response.text
    job = client.get(response.headers["location"]).json()
    assert job["kinds"] == [kind] and job["state"] == "queued"


@pytest.mark.parametrize("kind", PATHS)
@pytest.mark.parametrize(
    "body, loc",
    [
        ({"cloud": {"points_b64": CLOUD["points_b64"]}}, ["body", "cloud", "viewpoint"]),
        ({"cloud": {**CLOUD, "viewpoint": [0.6, 0.2]}}, ["body", "cloud", "viewpoint"]),
        ({"cloud": {**CLOUD, "points_b64": encode_b64_points(np.array([[0.0, np.nan, 0.0]]))}},
         ["body", "cloud", "points_b64"]),
        ({"cloud": {"viewpoint": [0, 0, 1]}}, ["body", "cloud"]),
        ({"cloud": CLOUD, "grasps": [{"position": [0, 0, 0], "orientation": [0, 0, 1]}]},
         ["body", "grasps", 0, "orientation"]),
        ({"cloud": CLOUD, "max_candidates": 0}, ["body", "max_candidates"]),
        ({"cloud": CLOUD, "grasps": [POSE], "extra": 1}, ["body", "extra"]),
    ],
)
def test_bad_request_is_422_naming_the_field(client, kind, body, loc):
    response = client.post(PATHS[kind], json=body)
    assert response.status_code == 422, response.text
    assert loc in locs(response)


def test_non_finite_viewpoint_is_422_at_its_position(client):
    raw = '{"cloud": {"points": [[0, 0, 0]], "viewpoint": [0, NaN, 1]}}'
    response = client.post(PATHS["classify"], content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert ["body", "cloud", "viewpoint", 1] in locs(response)


@pytest.mark.parametrize("field, value", [("top_k", 0), ("grasps", [POSE] * 1001)])
def test_classify_limits(client, field, value):
    response = client.post(PATHS["classify"], json={"cloud": CLOUD, field: value})
    assert response.status_code == 422 and ["body", field] in locs(response)


@pytest.mark.parametrize("field, value", [("sample_points", -1), ("sample_points", 100_001), ("max_exemplars", -1)])
def test_retrieve_limits(client, field, value):
    response = client.post(PATHS["retrieve"], json={"cloud": CLOUD, field: value})
    assert response.status_code == 422 and ["body", field] in locs(response)


def test_both_endpoints_and_kinds_are_in_the_openapi_contract(client):
    doc = client.get("/openapi.json").json()
    assert {"/v1/grasps/classify", "/v1/shapes/retrieve"} <= set(doc["paths"])
    grasp = doc["components"]["schemas"]["GraspOut"]["properties"]
    assert {"pose", "pregrasp", "width", "score", "standoff", "roll"} <= set(grasp)
    exemplar = doc["components"]["schemas"]["Exemplar"]["properties"]
    assert {"object_id", "category", "weight", "label", "transform"} <= set(exemplar)


@pytest.mark.parametrize("request_model", ["ClassifyRequest", "RetrieveRequest"])
def test_unasked_candidate_count_is_the_one_the_evaluations_judge(request_model):
    # one source (graspdb.defaults) for the API, the CLI, the workers and the evaluations, which
    # judge DEFAULT_CANDIDATES as "what a robot gets unasked"
    import api.classify
    import api.retrieve
    from graspdb.defaults import DEFAULT_CANDIDATES

    model = getattr(api.classify, request_model, None) or getattr(api.retrieve, request_model)
    assert model.model_fields["max_candidates"].default == DEFAULT_CANDIDATES == 200
