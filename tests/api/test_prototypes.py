"""POST /v1/prototypes/fit and GET /v1/prototypes: validation names the field; valid requests are queued."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points

POINTS = np.random.default_rng(0).uniform(-0.1, 0.1, size=(50, 3))
CLOUD = {"points_b64": encode_b64_points(POINTS), "viewpoint": [0.6, 0.2, 0.5], "frame_id": "camera"}
PATH = "/v1/prototypes/fit"


def locs(response) -> list[list]:
    return [e["loc"] for e in response.json()["detail"]]


def test_a_valid_fit_without_a_worker_is_a_queued_prototypes_job(client):
    body = {"cloud": CLOUD, "top_k": 3, "workspace": {"min": [-1, -1, 0], "max": [1, 1, 1]},
            "approach_cone": {"axis": [0, 0, -1], "max_angle_deg": 60}, "seed": 4}
    response = client.post(PATH, json=body, params={"wait": 0})
    assert response.status_code == 202, response.text
    job = client.get(response.headers["location"]).json()
    assert job["kinds"] == ["prototypes"] and job["state"] == "queued"


def test_a_prototypes_item_is_accepted_inside_a_batch_job(client):
    response = client.post("/v1/jobs", json={"items": [{"kind": "prototypes", "request": {"cloud": CLOUD}}]})
    assert response.status_code == 202, response.text
    assert client.get(response.headers["location"]).json()["kinds"] == ["prototypes"]


@pytest.mark.parametrize("body, loc", [
    ({"cloud": {"points_b64": CLOUD["points_b64"]}}, ["body", "cloud", "viewpoint"]),
    ({"cloud": CLOUD, "top_k": 0}, ["body", "top_k"]),
    ({"cloud": CLOUD, "approach_cone": {"axis": [0, 0, 0]}}, ["body", "approach_cone", "axis"]),
    ({"cloud": CLOUD, "approach_cone": {"axis": [0, 0, 1], "max_angle_deg": 0}}, ["body", "approach_cone", "max_angle_deg"]),
    ({"cloud": CLOUD, "approach_cone": {"axis": [0, 0, 1], "max_angle_deg": 181}}, ["body", "approach_cone", "max_angle_deg"]),
    ({"cloud": CLOUD, "workspace": {"min": [1, 0, 0], "max": [0, 1, 1]}}, ["body", "workspace"]),
    ({"cloud": CLOUD, "workspace": {"min": [0, 0], "max": [1, 1, 1]}}, ["body", "workspace", "min"]),
    ({"cloud": CLOUD, "seed": -1}, ["body", "seed"]),
    ({"cloud": CLOUD, "extra": 1}, ["body", "extra"]),
])
def test_bad_request_is_422_naming_the_field(client, body, loc):
    response = client.post(PATH, json=body)
    assert response.status_code == 422, response.text
    assert loc in locs(response)


def test_the_dictionary_is_listed_from_the_store(client, tiny_store):
    from models_store.store import Store
    from workers.prototypes.artifacts import load_prototype_model

    response = client.get("/v1/prototypes")
    assert response.status_code == 200, response.text
    doc = response.json()
    d = load_prototype_model(Store.open(tiny_store)).dictionary
    assert [p["id"] for p in doc["prototypes"]] == d.ids
    assert doc["preshapes"] == d.preshape_names and "eigengap" in doc["criterion"]
    first = doc["prototypes"][0]
    assert np.allclose(first["points"], d.part(0)[0]) and first["cluster_size"] == int(d.cluster_size[0])


def test_fit_and_list_are_in_the_openapi_contract(client):
    doc = client.get("/openapi.json").json()
    assert {"/v1/prototypes/fit", "/v1/prototypes"} <= set(doc["paths"])
    fit = doc["components"]["schemas"]["PrototypeFit"]["properties"]
    assert {"prototype_id", "preshape", "score", "fitted_pose", "grasp"} <= set(fit)
    assert "prototypes" in str(doc["components"]["schemas"])


def test_visibility_is_accepted_when_true_and_refused_naming_the_field_when_false():
    from pydantic import ValidationError

    from api.prototypes import PrototypeFitRequest

    cloud = {"points": [[0.0, 0.0, 0.0]] * 3, "viewpoint": [0.5, 0.0, 0.5]}
    assert PrototypeFitRequest.model_validate({"cloud": cloud, "visibility": True}).visibility is True
    with pytest.raises(ValidationError) as refused:
        PrototypeFitRequest.model_validate({"cloud": cloud, "visibility": False})
    assert refused.value.errors()[0]["loc"] == ("visibility",)
