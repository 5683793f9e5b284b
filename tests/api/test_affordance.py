"""POST /v1/affordance validation: each bad input is a 4xx naming the field (nothing queued)."""
from __future__ import annotations

import numpy as np
import pytest

from graspdb.wire import encode_b64_points

GOOD = {"object": {"points": [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0]], "frame_id": "table"}, "history": []}


def locs(response) -> list[list]:
    return [e["loc"] for e in response.json()["detail"]]


@pytest.mark.parametrize(
    "raw, loc",
    [
        ('{"object": {"points": [[0, 0, NaN]]}}', ["body", "object", "points", 0, 2]),
        ('{"object": {"points": [[Infinity, 0, 0]]}}', ["body", "object", "points", 0, 0]),
        ('{"object": {"points": [[0, 0, 0]]}, "history": [{"position": [0,0,0], "force": [0,0,-Infinity],'
         ' "torque": [0,0,0], "success": true}]}', ["body", "history", 0, "force", 2]),
        ('{"object": {"points": [[0, 0, 0]]}, "query_points": [[0, NaN, 0]]}', ["body", "query_points", 0, 1]),
    ],
)
def test_non_finite_numbers_are_422_at_their_position(client, raw, loc):
    response = client.post("/v1/affordance", content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422
    assert loc in locs(response)


@pytest.mark.parametrize(
    "cloud, loc, message",
    [
        ({"points": []}, ["body", "object", "points"], "empty cloud"),
        ({"points": [[0.0, 0.0]]}, ["body", "object", "points", 0], "at least 3"),
        ({"points_b64": "@@@"}, ["body", "object", "points_b64"], "malformed base64"),
        ({"points_b64": encode_b64_points(np.zeros((2, 3)))[:-4]}, ["body", "object", "points_b64"], "whole number"),
        ({"points_b64": encode_b64_points(np.array([[0.0, np.nan, 0.0]]))}, ["body", "object", "points_b64"], "NaN"),
        ({}, ["body", "object"], "exactly one of"),
        ({"points": [[0, 0, 0]], "points_b64": "AAAA"}, ["body", "object"], "exactly one of"),
        ({"cloud_id": "0" * 32}, ["body", "object", "cloud_id"], "unknown or expired"),
    ],
)
def test_bad_cloud_is_422_naming_the_field(client, cloud, loc, message):
    response = client.post("/v1/affordance", json={"object": cloud})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert any(e["loc"] == loc and message in e["msg"] for e in detail), detail


def test_point_limit_is_422(make_client):
    client = make_client(max_points=2)
    response = client.post("/v1/affordance", json={"object": {"points": [[0, 0, 0]] * 3}})
    assert response.status_code == 422
    assert "limit of 2" in response.json()["detail"][0]["msg"]


def test_oversize_body_is_413(make_client):
    client = make_client(max_body_bytes=1000)
    response = client.post("/v1/affordance", json={"object": {"points": [[0.123456, 0.0, 0.0]] * 200}})
    assert response.status_code == 413


def test_unknown_field_is_422(client):
    response = client.post("/v1/affordance", json={**GOOD, "histroy": []})
    assert response.status_code == 422
    assert ["body", "histroy"] in locs(response)


def test_valid_request_without_worker_is_202_with_location(client):
    response = client.post("/v1/affordance", json=GOOD, params={"wait": 0})
    assert response.status_code == 202
    job_id = response.json()["id"]
    assert response.headers["location"] == f"/v1/jobs/{job_id}"
    assert int(response.headers["retry-after"]) >= 1
    job = client.get(response.headers["location"]).json()
    assert job["state"] == "queued" and job["kinds"] == ["affordance"] and job["results"] == [None]


def test_upload_ply_then_name_it_by_cloud_id(client):
    ply = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n0.04 0 0\n"
    up = client.post("/v1/clouds", files={"file": ("top.ply", ply)})
    assert up.status_code == 201, up.text
    assert up.json()["points"] == 2
    response = client.post("/v1/affordance", json={"object": {"cloud_id": up.json()["cloud_id"]}}, params={"wait": 0})
    assert response.status_code == 202


def test_upload_of_garbage_is_422_on_file(client):
    response = client.post("/v1/clouds", files={"file": ("x.ply", b"hello")})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "file"]
