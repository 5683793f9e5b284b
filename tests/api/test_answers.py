"""How an algorithm endpoint answers once its item has a result: inline 200, or the item's error
as the status the endpoint would give. A thread stands in for the worker and writes the result
into the real job record, as ``workers.tasks.run_item`` does."""
from __future__ import annotations

import json
import threading
import time
import uuid

import pytest
import redis

from api.waiter import CompletionWaiter
from tests.api.test_affordance import GOOD
from workers.jobstore import JobStore, idempotency_key

ANSWER = {
    "probabilities": [0.25, 0.75],
    "com": {"position": [0.02, 0.0, 0.0], "covariance": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]]},
    "mass": {"value": 0.2, "std": 0.01},
    "next_best": [0.04, 0.0, 0.0],
    "frame_id": "table",
}


def fake_worker(redis_url: str, key: str, result: dict | None, delay: float = 0.3, cancel: bool = False):
    """Find the job the request with Idempotency-Key ``key`` made; record ``result`` (or cancel)."""

    def run():
        client = redis.Redis.from_url(redis_url)
        jobs = JobStore(client, 60)
        deadline = time.monotonic() + 10
        while (claimed := client.get(idempotency_key(key))) is None or jobs.get(claimed.split()[0].decode()) is None:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        job_id = claimed.split()[0].decode()
        time.sleep(delay)  # the request is waiting on the job's channel by now
        if cancel:
            jobs.cancel(job_id)
        else:
            jobs.put_result(job_id, 0, json.dumps(result))
        client.close()

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def post_waiting(client, redis_server, result=None, cancel=False, wait=5):
    key = uuid.uuid4().hex
    worker = fake_worker(redis_server.url, key, result, cancel=cancel)
    t = time.monotonic()
    response = client.post("/v1/affordance", json=GOOD, params={"wait": wait}, headers={"Idempotency-Key": key})
    worker.join()
    return response, time.monotonic() - t


def test_result_within_wait_is_answered_inline(client, redis_server):
    response, seconds = post_waiting(client, redis_server, ANSWER)
    assert response.status_code == 200, response.text
    assert response.json() == ANSWER
    assert seconds < 3  # woken by the job's channel, not by the end of ?wait=5


@pytest.mark.parametrize(
    "error, status, detail",
    [
        ({"type": "input_error", "field": "history[0].force", "message": "5 kN is not a wrist reading"}, 422,
         [{"loc": ["body", "history", 0, "force"], "msg": "5 kN is not a wrist reading", "type": "value_error"}]),
        ({"type": "store_error", "message": "no affordance model"}, 503, "store unavailable: no affordance model"),
    ],
)
def test_item_error_is_the_endpoints_status(client, redis_server, error, status, detail):
    response, _ = post_waiting(client, redis_server, {"error": error})
    assert response.status_code == status
    assert response.json()["detail"] == detail


def test_cancelled_while_waiting_is_409_at_once(client, redis_server, monkeypatch):
    # the periodic re-read pushed out of reach: only the cancel's message can answer within the wait
    monkeypatch.setattr(CompletionWaiter, "recheck_after", lambda self: 30.0)
    response, seconds = post_waiting(client, redis_server, cancel=True, wait=20)
    assert response.status_code == 409
    assert seconds < 10


def test_no_result_within_wait_is_202_to_poll(client):
    t = time.monotonic()
    response = client.post("/v1/affordance", json=GOOD, params={"wait": 0.5})
    assert response.status_code == 202 and 0.5 <= time.monotonic() - t < 3
    assert response.headers["location"] == f"/v1/jobs/{response.json()['id']}"


def test_wait_is_capped_at_wait_max(make_client):
    client = make_client(wait_max=0.2)
    t = time.monotonic()
    assert client.post("/v1/affordance", json=GOOD, params={"wait": 30}).status_code == 202
    assert time.monotonic() - t < 2


def test_job_document_lists_results_and_errors_in_item_order(client, redis_server):
    job_id = client.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": GOOD}] * 3}).json()["id"]
    jobs = JobStore(redis.Redis.from_url(redis_server.url), 60)
    jobs.put_result(job_id, 2, json.dumps(ANSWER))
    jobs.put_result(job_id, 0, json.dumps({"error": {"type": "input_error", "field": "object", "message": "bad"}}))
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "running" and job["progress"] == {"done": 2, "total": 3}
    assert job["results"] == [{"error": {"type": "input_error", "field": "object", "message": "bad"}}, None, ANSWER]
    jobs.put_result(job_id, 1, json.dumps(ANSWER))
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "done" and job["finished_at"] is not None
