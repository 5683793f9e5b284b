"""End to end over HTTP: uvicorn API → Redis → Celery worker process → real affordance model.

The crash tests kill the real worker with SIGKILL and the real Redis server mid-work.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from graspdb.wire import encode_b64_points
from tests.integration.servers import ApiProcess, heartbeats, wait_job

pytestmark = pytest.mark.integration


def top_surface(length: float = 0.12, width: float = 0.04, height: float = 0.05, step: float = 0.005) -> np.ndarray:
    """Top-surface points of a box lying on the table (table frame, z up), metres."""
    x, y = np.meshgrid(np.arange(0, length + 1e-9, step), np.arange(0, width + 1e-9, step))
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, height)], axis=1)


POINTS = top_surface()
CENTRE = POINTS.mean(axis=0)


def request(n_query: int = 4) -> dict:
    """An affordance request whose answer has ``n_query`` probabilities (tells items apart)."""
    return {
        "object": {"points_b64": encode_b64_points(POINTS), "frame_id": "tray_link"},
        "history": [{"position": CENTRE.tolist(), "force": [0.0, 0.0, -2.0], "torque": [0.0, 0.0, 0.0], "success": True}],
        "query_points": POINTS[:n_query].tolist(),
    }


def test_affordance_answers_inline_with_the_frame_echoed(http):
    response = http.post("/v1/affordance", json=request(5), params={"wait": 30})
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["frame_id"] == "tray_link"
    assert len(body["probabilities"]) == 5
    assert all(0.0 <= p <= 1.0 for p in body["probabilities"])
    assert np.asarray(body["com"]["covariance"]).shape == (3, 3)
    assert len(body["next_best"]) == 3


def test_batch_results_come_back_in_item_order(http):
    items = [{"kind": "affordance", "request": request(n)} for n in range(1, 7)]
    accepted = http.post("/v1/jobs", json={"items": items})
    assert accepted.status_code == 202
    job = wait_job(http, accepted.json()["id"], timeout=120)
    assert job["state"] == "done" and job["progress"] == {"done": 6, "total": 6}
    assert [len(r["probabilities"]) for r in job["results"]] == list(range(1, 7))


def test_algorithm_error_from_the_worker_is_422_naming_the_field(http):
    body = request(2)
    body["history"][0]["force"] = [0.0, 0.0, -5000.0]  # 5 kN: not a wrist reading
    response = http.post("/v1/affordance", json=body, params={"wait": 30})
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"][:3] == ["body", "history", 0]


@pytest.mark.slow(seconds=15)
def test_worker_killed_mid_batch_every_item_completes_once(http, worker, env):
    n = 24
    items = [{"kind": "affordance", "request": request(1 + i % 8)} for i in range(n)]
    job_id = http.post("/v1/jobs", json={"items": items}).json()["id"]
    deadline = time.monotonic() + 60
    while http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"] < 3:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    worker.kill()
    stalled = http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"]
    time.sleep(1.0)
    assert http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"] == stalled  # nobody works now
    assert stalled < n
    worker.start()
    job = wait_job(http, job_id, timeout=120)
    assert job["progress"] == {"done": n, "total": n}
    assert [len(r["probabilities"]) for r in job["results"]] == [1 + i % 8 for i in range(n)]


def test_result_survives_an_api_restart(http, env, tmp_path):
    job_id = http.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": request(3)}]}).json()["id"]
    first = wait_job(http, job_id, timeout=60)
    other = ApiProcess(env, tmp_path / "api2.log").start()
    try:
        import httpx

        again = httpx.get(f"{other.url}/v1/jobs/{job_id}", timeout=10).json()
    finally:
        other.stop()
    assert again["results"] == first["results"]


@pytest.mark.slow(seconds=18)
def test_redis_restart_gives_503_then_recovers_without_losing_accepted_jobs(http, redis_server, worker):
    items = [{"kind": "affordance", "request": request(2)} for _ in range(8)]
    job_id = http.post("/v1/jobs", json={"items": items}).json()["id"]
    redis_server.stop(sig=9)  # a crash: only what AOF has on disk survives
    assert http.get("/readyz").status_code == 503
    down = http.post("/v1/jobs", json={"items": items[:1]})
    assert down.status_code == 503 and "retry-after" in down.headers
    redis_server.start()
    deadline = time.monotonic() + 60
    while http.get("/readyz").status_code != 200:
        assert time.monotonic() < deadline, "API did not recover by itself"
        time.sleep(0.2)
    job = wait_job(http, job_id, timeout=120)
    assert job["progress"] == {"done": 8, "total": 8}
    assert all(len(r["probabilities"]) == 2 for r in job["results"])
    deadline = time.monotonic() + 30
    while not heartbeats(redis_server.url):
        assert time.monotonic() < deadline, "worker did not reconnect"
        time.sleep(0.2)


@pytest.mark.slow(seconds=10)
def test_a_job_whose_messages_were_lost_is_re_enqueued_by_the_sweep(http, redis_server, worker, env):
    """The API died after writing the job, before publishing it: the workers' sweep finds it."""
    import uuid
    from types import SimpleNamespace

    import redis

    from api.affordance import KIND
    from graspdb.settings import Settings
    from workers.jobstore import JobStore

    jobs = JobStore(redis.Redis.from_url(redis_server.url), 3600)
    ctx = SimpleNamespace(settings=Settings(), redis=jobs.redis)
    payload = KIND.to_payload(KIND.request_model.model_validate(request(3)), ctx)
    job_id = uuid.uuid4().hex
    jobs.create(job_id, ["affordance"], [payload])  # recorded, never enqueued
    job = wait_job(http, job_id, timeout=60)  # requeue_after is 6 s in these tests
    assert job["state"] == "done" and len(job["results"][0]["probabilities"]) == 3
