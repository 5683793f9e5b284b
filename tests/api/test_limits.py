"""Request limits from the one settings object: body size (413), points per cloud, batch size."""
from __future__ import annotations

import json

import numpy as np

from graspdb.wire import encode_b64_points
from tests.api.test_jobs import ITEM


def test_oversize_batch_body_is_413_before_parsing(make_client):
    client = make_client(max_body_bytes=2000)
    response = client.post("/v1/jobs", json={"items": [ITEM] * 40})
    assert response.status_code == 413
    assert client.post("/v1/jobs", json={"items": [ITEM]}).status_code == 202


def test_oversize_upload_is_413(make_client):
    client = make_client(max_body_bytes=1000)
    ply = b"ply\nformat ascii 1.0\nelement vertex 200\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    response = client.post("/v1/clouds", files={"file": ("big.ply", ply + b"0.1 0.2 0.3\n" * 200)})
    assert response.status_code == 413


def test_point_limit_applies_to_base64_clouds_and_uploads(make_client):
    client = make_client(max_points=10)
    b64 = {"object": {"points_b64": encode_b64_points(np.zeros((11, 3)))}}
    response = client.post("/v1/affordance", json=b64)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "object", "points_b64"]
    ply = b"ply\nformat ascii 1.0\nelement vertex 11\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    up = client.post("/v1/clouds", files={"file": ("c.ply", ply + b"0 0 0\n" * 11)})
    assert up.status_code == 422 and "limit of 10" in up.json()["detail"][0]["msg"]


def test_point_limit_applies_to_every_batch_item(make_client):
    client = make_client(max_points=2)
    big = {"kind": "affordance", "request": {"object": {"points": [[0, 0, 0]] * 3}}}
    response = client.post("/v1/jobs", json={"items": [ITEM, big]})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "items", 1, "request", "object", "points"]


def test_coordinates_beyond_the_magnitude_bound_are_422(client):
    response = client.post("/v1/affordance", json={"object": {"points": [[1e300, 0, 0]]}})
    assert response.status_code == 422
    b64 = client.post("/v1/affordance", json={"object": {"points_b64": encode_b64_points(np.array([[3e38, 0, 0]]))}})
    assert b64.status_code == 422 and "wrong units" in b64.json()["detail"][0]["msg"]


def test_batch_limit_is_in_the_openapi_document(make_client):
    doc = make_client(max_batch_items=7).get("/openapi.json").json()
    items = doc["components"]["schemas"]["JobRequest"]["properties"]["items"]
    assert items["maxItems"] == 7 and items["minItems"] == 1


def test_413_is_json_and_a_chunked_body_is_cut_off_while_read(make_client):
    client = make_client(max_body_bytes=1000)
    declared = client.post("/v1/jobs", json={"items": [ITEM] * 40})
    assert declared.status_code == 413
    assert declared.json() == {"detail": "request body over the limit of 1000 bytes"}

    def chunks():  # no Content-Length: counted as it arrives
        yield b'{"items": ['
        for _ in range(40):
            yield json.dumps(ITEM).encode() + b","
        yield b"]}"

    chunked = client.post("/v1/jobs", content=chunks(), headers={"content-type": "application/json"})
    assert chunked.status_code == 413
    assert chunked.json() == {"detail": "request body over the limit of 1000 bytes"}


def test_without_the_key_an_oversize_body_is_401_not_413(make_client):
    client = make_client(api_key="k", max_body_bytes=100)
    assert client.post("/v1/jobs", json={"items": [ITEM] * 10}).status_code == 401
    assert client.post("/v1/jobs", json={"items": [ITEM] * 10}, headers={"X-API-Key": "k"}).status_code == 413
