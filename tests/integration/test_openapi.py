"""Schemathesis over the OpenAPI document, in-process (ASGI), with a real Redis, the real tiny
store and a real worker behind it: no generated request may get a server error (5xx), every
answer must match its documented schema, and no item the generated requests queued may fail
inside the worker with an internal error (what the endpoint would have answered as a 500 had
it waited longer).

Bounded: ``MAX_EXAMPLES`` examples per operation, a short ``wait_default``, and at most
``DRAIN_SECONDS`` for the queued items to run (the rest are cancelled), so it runs in about a
minute.
"""
from __future__ import annotations

import os
import time

import pytest
import redis
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance, status_code_conformance

from api.app import create_app
from graspdb.settings import Settings
from workers.jobstore import JobStore

pytestmark = pytest.mark.integration

MAX_EXAMPLES = 25
DRAIN_SECONDS = 60


def operations(app) -> list:
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


def jobs_since(jobs: JobStore, t0: float) -> list[str]:
    _, records = jobs.list(0, 10_000)
    return [r.id for r in records if r.created_at >= t0]


def drain(jobs: JobStore, ids: list[str], seconds: float) -> list:
    """The job records once all are finished, or after ``seconds`` (the unfinished cancelled)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        records = [jobs.get(i, with_results=True) for i in ids]
        if all(r.state != "queued" and r.state != "running" for r in records):
            return records
        time.sleep(0.5)
    for i in ids:
        jobs.cancel(i)
    return [jobs.get(i, with_results=True) for i in ids]


def test_no_server_errors_and_answers_match_the_schema(redis_server, tiny_store, worker):
    t0 = time.time()
    app = create_app(Settings(redis_url=redis_server.url, store=tiny_store, wait_default=0.5))
    ops = operations(app)
    assert {op.path for op in ops} >= {"/v1/affordance", "/v1/jobs", "/v1/jobs/{job_id}", "/v1/store/objects"}
    for op in ops:

        @given(case=op.as_strategy())
        # CI replays one fixed set of examples (no flaky landing); a developer's run explores.
        @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None, derandomize=bool(os.environ.get("CI")),
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
        def check(case):
            case.call_and_validate(checks=[not_a_server_error, status_code_conformance, response_schema_conformance])

        check()

    jobs = JobStore(redis.Redis.from_url(redis_server.url), 60)
    records = drain(jobs, jobs_since(jobs, t0), DRAIN_SECONDS)
    failed = [(r.kinds[i], res["error"]) for r in records for i, res in enumerate(r.results)
              if res is not None and res.get("error", {}).get("type") == "internal_error"]
    assert records and not failed, failed
