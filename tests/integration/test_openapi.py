"""Schemathesis over the OpenAPI document, in-process (ASGI), with a real Redis, the real tiny
store and a real worker behind it: no generated request may get a server error (5xx), and every
answer must match its documented schema.

Bounded: ``MAX_EXAMPLES`` examples per operation and a short ``wait_default``, so it runs in
well under two minutes.
"""
from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance, status_code_conformance

from api.app import create_app
from graspdb.settings import Settings

pytestmark = pytest.mark.integration

MAX_EXAMPLES = 25


def operations(app) -> list:
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    return [result.ok() for result in schema.get_all_operations()]


def test_no_server_errors_and_answers_match_the_schema(redis_server, tiny_store, worker):
    app = create_app(Settings(redis_url=redis_server.url, store=tiny_store, wait_default=0.5))
    ops = operations(app)
    assert {op.path for op in ops} >= {"/v1/affordance", "/v1/jobs", "/v1/jobs/{job_id}", "/v1/store/objects"}
    for op in ops:

        @given(case=op.as_strategy())
        @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
        def check(case):
            case.call_and_validate(checks=[not_a_server_error, status_code_conformance, response_schema_conformance])

        check()
