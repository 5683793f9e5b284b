"""Batch jobs at the API: validation, idempotency, paging, cancel, records outliving the app."""
from __future__ import annotations

import base64
import uuid

import numpy as np

from tests.api.test_affordance import GOOD

ITEM = {"kind": "affordance", "request": GOOD}


def test_batch_is_202_with_location_and_queued_items(client):
    response = client.post("/v1/jobs", json={"items": [ITEM] * 3})
    assert response.status_code == 202
    job = client.get(response.headers["location"]).json()
    assert job["progress"] == {"done": 0, "total": 3}
    assert job["results"] == [None, None, None]


def test_unknown_kind_is_422_on_kind(client):
    response = client.post("/v1/jobs", json={"items": [{"kind": "teleport", "request": {}}]})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"][:4] == ["body", "items", 0, "kind"]


def test_bad_item_request_names_the_item(client):
    bad = {"kind": "affordance", "request": {"object": {"points_b64": "%%%"}}}
    response = client.post("/v1/jobs", json={"items": [ITEM, bad]})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "items", 1, "request", "object", "points_b64"]


def test_batch_size_limit(make_client):
    client = make_client(max_batch_items=2)
    response = client.post("/v1/jobs", json={"items": [ITEM] * 3})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "items"]


def test_empty_batch_is_422(client):
    assert client.post("/v1/jobs", json={"items": []}).status_code == 422


def test_idempotency_key_same_body_same_job_other_body_422(client):
    key = uuid.uuid4().hex
    first = client.post("/v1/jobs", json={"items": [ITEM]}, headers={"Idempotency-Key": key})
    # Same content, other key order and spacing: still the same body.
    again = client.post("/v1/jobs", content='{"items":[{"request":%s,"kind":"affordance"}]}' % (
        '{"history": [], "object": {"frame_id": "table", "points": [[0, 0, 0], [0.04, 0, 0]]}}'),
        headers={"Idempotency-Key": key, "content-type": "application/json"})
    other = client.post("/v1/jobs", json={"items": [ITEM, ITEM]}, headers={"Idempotency-Key": key})
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"]
    assert other.status_code == 422
    assert other.json()["detail"][0]["loc"] == ["header", "Idempotency-Key"]


def test_unknown_job_is_404_and_malformed_id_422(client):
    assert client.get(f"/v1/jobs/{uuid.uuid4().hex}").status_code == 404
    assert client.delete(f"/v1/jobs/{uuid.uuid4().hex}").status_code == 404
    assert client.get("/v1/jobs/not-a-job").status_code == 422


def test_cancel_marks_the_job_cancelled(client):
    job_id = client.post("/v1/jobs", json={"items": [ITEM] * 2}).json()["id"]
    response = client.delete(f"/v1/jobs/{job_id}")
    assert response.status_code == 200
    assert response.json()["state"] == "cancelled"
    assert client.get(f"/v1/jobs/{job_id}").json()["state"] == "cancelled"


def test_list_is_paged_newest_first(client):
    ids = [client.post("/v1/jobs", json={"items": [ITEM]}).json()["id"] for _ in range(3)]
    page = client.get("/v1/jobs", params={"offset": 0, "limit": 2}).json()
    assert [j["id"] for j in page["items"]] == ids[::-1][:2]
    assert page["total"] >= 3 and page["limit"] == 2
    second = client.get("/v1/jobs", params={"offset": 2, "limit": 1}).json()
    assert second["items"][0]["id"] == ids[0]


def test_job_record_outlives_the_app(make_client):
    job_id = make_client().post("/v1/jobs", json={"items": [ITEM]}).json()["id"]
    job = make_client().get(f"/v1/jobs/{job_id}")  # a new app: new process state, same Redis
    assert job.status_code == 200 and job.json()["id"] == job_id


def test_idempotency_key_on_an_algorithm_endpoint(client):
    key = uuid.uuid4().hex
    first = client.post("/v1/affordance", json=GOOD, params={"wait": 0}, headers={"Idempotency-Key": key})
    again = client.post("/v1/affordance", json=GOOD, params={"wait": 0}, headers={"Idempotency-Key": key})
    assert first.status_code == again.status_code == 202 and first.json()["id"] == again.json()["id"]
    other = client.post("/v1/affordance", json={**GOOD, "history": [{"position": [0, 0, 0], "force": [0, 0, -1],
                                                                    "torque": [0, 0, 0], "success": False}]},
                        params={"wait": 0}, headers={"Idempotency-Key": key})
    assert other.status_code == 422


def test_job_records_expire_after_job_expiry(make_client, redis_server):
    import redis

    client = make_client(job_expiry=50)
    job_id = client.post("/v1/jobs", json={"items": [ITEM]}).json()["id"]
    r = redis.Redis.from_url(redis_server.url)
    assert 0 < r.ttl(f"graspdb:job:{job_id}") <= 50
    assert 0 < r.ttl(f"graspdb:job:{job_id}:items") <= 50


def test_cancel_after_done_keeps_done(client, redis_server):
    import json

    import redis

    from workers.jobstore import JobStore

    job_id = client.post("/v1/jobs", json={"items": [ITEM]}).json()["id"]
    JobStore(redis.Redis.from_url(redis_server.url), 60).put_result(job_id, 0, json.dumps({"error": {"type": "x"}}))
    assert client.delete(f"/v1/jobs/{job_id}").json()["state"] == "done"


def test_missing_kind_is_422_on_kind(client):
    response = client.post("/v1/jobs", json={"items": [ITEM, {"request": GOOD}]})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "items", 1, "kind"]


def test_batch_past_the_queue_limit_is_503_whole_with_nothing_recorded(make_client):
    client = make_client()
    depth = client.get("/readyz").json()["queued_items"]
    limited = make_client(max_queued_items=depth + 3)
    total_before = limited.get("/v1/jobs").json()["total"]
    assert limited.post("/v1/jobs", json={"items": [ITEM] * 2}).status_code == 202
    refused = limited.post("/v1/jobs", json={"items": [ITEM] * 2})
    assert refused.status_code == 503
    assert refused.headers["retry-after"] == "5" and "queue full" in refused.json()["detail"]
    assert limited.get("/v1/jobs").json()["total"] == total_before + 1  # no record of the refused batch
    ready = limited.get("/readyz").json()
    assert (ready["queued_items"], ready["max_queued_items"]) == (depth + 2, depth + 3)
    # One item still fits, through the single-request endpoint too; then nothing does.
    assert limited.post("/v1/affordance", json=GOOD).status_code == 202
    assert limited.post("/v1/affordance", json=GOOD).status_code == 503


def test_cancel_frees_the_queue_places(make_client):
    client = make_client()
    depth = client.get("/readyz").json()["queued_items"]
    limited = make_client(max_queued_items=depth + 2)
    job_id = limited.post("/v1/jobs", json={"items": [ITEM] * 2}).json()["id"]
    assert limited.post("/v1/jobs", json={"items": [ITEM]}).status_code == 503
    limited.delete(f"/v1/jobs/{job_id}")
    assert limited.post("/v1/jobs", json={"items": [ITEM] * 2}).status_code == 202


def test_batch_larger_than_the_queue_is_422_on_items(make_client):
    response = make_client(max_queued_items=2).post("/v1/jobs", json={"items": [ITEM] * 3})
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "items"]
    assert "max_queued_items 2" in response.json()["detail"][0]["msg"]

def test_item_inputs_give_back_the_decoded_cloud_and_parameters(client):
    history = [{"position": [0.0, 0.0, 0.0], "force": [0.0, 0.0, -2.0], "torque": [0.0, 0.1, 0.0], "success": True}]
    request = {"object": {"points": [[0.0, 0.0, 0.0], [0.04, 0.0, 0.01]], "frame_id": "table"}, "history": history}
    job_id = client.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": request}]}).json()["id"]
    body = client.get(f"/v1/jobs/{job_id}/items/0/inputs").json()
    assert body["kind"] == "affordance"
    points = body["inputs"]["object_points"]
    assert points["shape"] == [2, 3]
    np.testing.assert_allclose(
        np.frombuffer(base64.b64decode(points["b64"]), dtype="<f4").reshape(points["shape"]),
        request["object"]["points"], atol=1e-7)
    assert body["inputs"]["history"] == history and body["inputs"]["frame_id"] == "table"


def test_item_inputs_of_an_unknown_job_or_item_are_404(client):
    assert client.get(f"/v1/jobs/{uuid.uuid4().hex}/items/0/inputs").status_code == 404
    job_id = client.post("/v1/jobs", json={"items": [ITEM]}).json()["id"]
    response = client.get(f"/v1/jobs/{job_id}/items/1/inputs")
    assert response.status_code == 404 and "has 1 items" in response.json()["detail"]


def test_item_inputs_whose_upload_expired_are_410(client, redis_server):
    import redis

    up = client.post("/v1/clouds", files={"file": ("c.ply", b"ply\nformat ascii 1.0\nelement vertex 1\n"
                                                   b"property float x\nproperty float y\nproperty float z\n"
                                                   b"end_header\n0 0 0\n")}).json()
    job_id = client.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": {
        "object": {"cloud_id": up["cloud_id"]}}}]}).json()["id"]
    redis.Redis.from_url(redis_server.url).delete(f"graspdb:array:{up['cloud_id']}")
    response = client.get(f"/v1/jobs/{job_id}/items/0/inputs")
    assert response.status_code == 410 and "expired" in response.json()["detail"]
