"""Clouds as a binary body (api/binary.py): POST /v1/clouds and the planning endpoints; bad input is 4xx naming the field."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from api.clouds import decode_b64_points

POINTS = np.random.default_rng(0).uniform(-0.1, 0.1, size=(50, 3)).astype("<f4")
OCTET = {"content-type": "application/octet-stream"}


def npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


@pytest.mark.parametrize("body, media", [(POINTS.tobytes(), "application/octet-stream"),
                                         (npy(POINTS), "application/x-npy"),
                                         (npy(POINTS.astype(np.float64)), "application/octet-stream")])
def test_binary_upload_stores_the_points(client, body, media):
    up = client.post("/v1/clouds", content=body, headers={"content-type": media})
    assert up.status_code == 201, up.text
    assert up.json()["points"] == len(POINTS)
    back = client.get(f"/v1/clouds/{up.json()['cloud_id']}").json()
    np.testing.assert_array_equal(decode_b64_points(back["points_b64"], "p", 100), POINTS)


@pytest.mark.parametrize("body, message", [(b"\x00" * 13, "not a whole number"), (b"", "empty"),
                                           (np.array([[0, np.nan, 0]], "<f4").tobytes(), "NaN"),
                                           (npy(np.zeros((4, 2))), "shape")])
def test_bad_binary_upload_is_422_on_body(client, body, message):
    response = client.post("/v1/clouds", content=body, headers=OCTET)
    assert response.status_code == 422, response.text
    (error,) = response.json()["detail"]
    assert error["loc"] == ["body"] and message in error["msg"]


def test_binary_classify_is_the_json_request_naming_an_upload(client):
    response = client.post("/v1/grasps/classify", content=POINTS.tobytes(), headers=OCTET,
                           params={"wait": 0, "viewpoint": "0.6,0.2,0.5", "frame_id": "camera",
                                   "request": json.dumps({"top_k": 3})})
    assert response.status_code == 202, response.text
    job = client.get(response.headers["location"]).json()
    assert job["kinds"] == ["classify"]


def test_binary_viewpoint_may_come_as_a_header(client):
    response = client.post("/v1/shapes/retrieve", content=POINTS.tobytes(),
                           headers={**OCTET, "x-viewpoint": "0.6,0.2,0.5"}, params={"wait": 0})
    assert response.status_code == 202, response.text


@pytest.mark.parametrize("params, loc", [
    ({}, ["body", "cloud", "viewpoint"]),
    ({"viewpoint": "0.6,0.2"}, ["query", "viewpoint"]),
    ({"viewpoint": "a,b,c"}, ["query", "viewpoint"]),
    ({"viewpoint": "0.6,0.2,0.5", "request": "{"}, ["query", "request"]),
    ({"viewpoint": "0.6,0.2,0.5", "request": "[1]"}, ["query", "request"]),
    ({"viewpoint": "0.6,0.2,0.5", "request": '{"cloud": {}}'}, ["query", "request", "cloud"]),
    ({"viewpoint": "0.6,0.2,0.5", "request": '{"top_k": 0}'}, ["body", "top_k"]),
])
def test_bad_binary_planning_request_is_422_naming_the_field(client, params, loc):
    response = client.post("/v1/grasps/classify", content=POINTS.tobytes(), headers=OCTET, params={"wait": 0, **params})
    assert response.status_code == 422, response.text
    assert loc in [e["loc"] for e in response.json()["detail"]]


def test_binary_bodies_are_in_the_openapi_contract(client):
    doc = client.get("/openapi.json").json()
    for path in ("/v1/clouds", "/v1/grasps/classify", "/v1/grasps/plan", "/v1/affordance"):
        content = doc["paths"][path]["post"]["requestBody"]["content"]
        assert {"application/octet-stream", "application/x-npy"} <= set(content)
    names = {p["name"] for p in doc["paths"]["/v1/grasps/classify"]["post"]["parameters"]}
    assert {"viewpoint", "frame_id", "request"} <= names


@pytest.mark.parametrize("path", ["/v1/clouds", "/v1/grasps/classify"])
def test_binary_bodies_obey_the_body_and_point_limits(make_client, path):
    client = make_client(max_body_bytes=1000, max_points=40)

    def chunks():  # no Content-Length: counted as it arrives
        for _ in range(20):
            yield b"\x00" * 120

    chunked = client.post(path, content=chunks(), headers=OCTET, params={"viewpoint": "0.6,0.2,0.5"})
    assert chunked.status_code == 413 and chunked.json() == {"detail": "request body over the limit of 1000 bytes"}
    many = client.post(path, content=POINTS[:41].tobytes(), headers=OCTET, params={"viewpoint": "0.6,0.2,0.5"})
    assert many.status_code == 422 and "more than the limit of 40" in many.json()["detail"][0]["msg"]
