"""Runaway items against the real worker: a time limit ends an item as a timeout and the worker
goes on serving; an item whose lease another run holds waits for it instead of running twice.

The slow request is a legitimate one: shape retrieval at its largest (100,000 sample points,
10,000 exemplars, 5,000 candidates on a 320×320-pixel view) takes seconds on the tiny store,
well past the limit. A gateway with a half-second retrieve limit (the test-only part: the
limit, not the work) sends it to the session's worker. Celery's pool checks the limits once a
second, so the item is stopped between 0.5 and 1.5 s after it started: the work must outlast
that on a fast machine too (200 candidates on a 120-pixel view no longer did once templates
were marched through a z-buffer).
"""
from __future__ import annotations

import time
import uuid

import pytest
from fastapi.testclient import TestClient

from api.affordance import KIND, AffordanceRequest
from api.app import create_app
from graspdb.defaults import MAX_CANDIDATES, MAX_EXEMPLARS, MAX_SAMPLE_POINTS
from graspdb.settings import Settings
from graspdb.wire import encode_b64_points
from tests.integration.servers import wait_job
from tests.integration.test_service import request as affordance_request
from tests.scenes import box_view
from workers.celery_app import enqueue
from workers.item_lease import ItemLease
from workers.jobstore import JobStore

pytestmark = pytest.mark.integration

LIMIT = 0.5


def slow_retrieve() -> dict:
    points, eye = box_view(pixels=320)
    return {"cloud": {"points_b64": encode_b64_points(points), "viewpoint": eye.tolist(), "frame_id": "table"},
            "sample_points": MAX_SAMPLE_POINTS, "max_exemplars": MAX_EXEMPLARS, "max_candidates": MAX_CANDIDATES}


@pytest.fixture(scope="module")
def strict(env, worker):
    """A gateway (in-process) on the session's Redis whose retrieve items may run half a second."""
    settings = Settings(redis_url=env["GRASPDB_REDIS_URL"], store=env["GRASPDB_STORE"],
                        item_time_limits={"retrieve": LIMIT})
    with TestClient(create_app(settings)) as client:
        yield client


def test_item_past_its_time_limit_ends_as_timeout_and_the_worker_goes_on(strict, http):
    items = [{"kind": "retrieve", "request": slow_retrieve()}, {"kind": "affordance", "request": affordance_request(3)}]
    started = time.monotonic()
    accepted = strict.post("/v1/jobs", json={"items": items})
    assert accepted.status_code == 202
    job = wait_job(http, accepted.json()["id"], timeout=120)
    assert job["state"] == "done"
    error = job["results"][0]["error"]
    assert error["type"] == "timeout" and error["limit_s"] == LIMIT, error
    assert len(job["results"][1]["probabilities"]) == 3  # the next item ran on the same worker
    assert time.monotonic() - started < 30
    # Inline, the endpoint answers 504 naming the limit; the worker still serves the next request.
    inline = strict.post("/v1/shapes/retrieve", json=slow_retrieve(), params={"wait": 60})
    assert inline.status_code == 504 and f"time limit of {LIMIT:g} s" in inline.json()["detail"]
    assert http.post("/v1/affordance", json=affordance_request(2), params={"wait": 30}).status_code == 200


def test_item_whose_lease_is_held_waits_for_it_and_runs_once(env, worker, http):
    """A second delivery while another run holds the lease is put back, not run alongside."""
    settings = Settings(redis_url=env["GRASPDB_REDIS_URL"], store=env["GRASPDB_STORE"])
    with TestClient(create_app(settings)) as client:
        ctx = client.app.state.ctx
        jobs: JobStore = ctx.jobs
        job_id = uuid.uuid4().hex
        payload = KIND.to_payload(AffordanceRequest.model_validate(affordance_request(2)), ctx)
        jobs.create(job_id, ["affordance"], [payload])
        holder = ItemLease(jobs.redis, job_id, 0, ttl=3)
        assert holder.acquire()  # "another worker is running it"
        with holder:
            enqueue(ctx.celery, settings, job_id, ["affordance"], [0])
            time.sleep(4)  # the worker got the message and put it back: nothing ran
            assert jobs.get(job_id).done == 0
        job = wait_job(http, job_id, timeout=60)  # released: the put-back message runs it, once
        assert job["state"] == "done" and len(job["results"][0]["probabilities"]) == 2
