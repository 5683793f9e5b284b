"""POST /v1/grasps/plan (job kind ``plan``): validation names the field; valid requests are queued."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points
from models_store.store import Store

POINTS = np.random.default_rng(0).uniform(-0.1, 0.1, size=(60, 3))
CLOUD = {"points_b64": encode_b64_points(POINTS), "viewpoint": [0.6, 0.2, 0.5], "frame_id": "camera"}
ATTEMPT = {"position": [0.0, 0.0, 0.05], "force": [0, 0, -3.0], "torque": [0, 0, 0], "success": True}
PATH = "/v1/grasps/plan"


def locs(response) -> list[list]:
    return [e["loc"] for e in response.json()["detail"]]


def test_valid_request_without_worker_is_202_of_kind_plan(client):
    body = {"cloud": CLOUD, "representations": ["cluster", "recognition"], "naive": False,
            "exclude_objects": [], "history": [ATTEMPT], "top_k": 5}
    response = client.post(PATH, json=body, params={"wait": 0})
    assert response.status_code == 202, response.text
    job = client.get(response.headers["location"]).json()
    assert job["kinds"] == ["plan"] and job["state"] == "queued"


def test_plan_is_a_kind_of_batch_jobs(client):
    response = client.post("/v1/jobs", json={"items": [{"kind": "plan", "request": {"cloud": CLOUD}}]})
    assert response.status_code == 202, response.text
    assert client.get(response.headers["location"]).json()["kinds"] == ["plan"]


@pytest.mark.parametrize("body, loc", [
    ({"cloud": CLOUD, "representations": ["cluster", "telepathy"]}, ["body", "representations", 1]),
    ({"cloud": CLOUD, "representations": []}, ["body", "representations"]),
    ({"cloud": CLOUD, "exclude_objects": ["no-such-object"]}, ["body", "exclude_objects", 0]),
    ({"cloud": CLOUD, "top_k": 0}, ["body", "top_k"]),
    ({"cloud": CLOUD, "history": [{**ATTEMPT, "force": [0, 0]}]}, ["body", "history", 0, "force"]),
    ({"cloud": CLOUD, "naive": "sometimes"}, ["body", "naive"]),
    ({"cloud": {"points_b64": CLOUD["points_b64"]}}, ["body", "cloud", "viewpoint"]),
])
def test_bad_request_is_422_naming_the_field(client, body, loc):
    response = client.post(PATH, json=body)
    assert response.status_code == 422, response.text
    assert loc in locs(response)


def test_naive_with_the_whole_store_excluded_is_422_on_exclude_objects(client, tiny_store):
    every = Store.open(tiny_store).object_ids
    response = client.post(PATH, json={"cloud": CLOUD, "naive": True, "exclude_objects": every})
    assert response.status_code == 422 and ["body", "exclude_objects"] in locs(response)
    # the collaborative planner still has the cluster: the same exclusion is accepted
    assert client.post(PATH, json={"cloud": CLOUD, "exclude_objects": every}, params={"wait": 0}).status_code == 202


def test_the_plan_endpoint_and_its_answer_are_in_the_openapi_contract(client):
    doc = client.get("/openapi.json").json()
    assert PATH in doc["paths"]
    schemas = doc["components"]["schemas"]
    assert {"pose", "pregrasp", "width", "score", "confidence", "contributions"} <= set(schemas["PlannedGrasp"]["properties"])
    assert {"object_id", "probability", "pose"} <= set(schemas["Hypothesis"]["properties"])
    assert {"grasps", "hypotheses", "frame_id"} <= set(schemas["PlanResponse"]["properties"])
    request = schemas["PlanRequest"]["properties"]
    assert {"cloud", "representations", "naive", "exclude_objects", "history", "top_k"} <= set(request)
