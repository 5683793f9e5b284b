"""Optional API key: 401 with no data when missing or wrong; health and docs stay open."""
from __future__ import annotations

import pytest

from tests.api.test_jobs import ITEM


@pytest.fixture
def locked(make_client):
    return make_client(api_key="s3cret")


@pytest.mark.parametrize("headers", [{}, {"X-API-Key": "wrong"}, {"X-API-Key": ""}])
def test_missing_or_wrong_key_is_401_without_data(locked, headers):
    for method, path in [("get", "/v1/store"), ("get", "/v1/jobs"), ("post", "/v1/jobs")]:
        response = getattr(locked, method)(path, headers=headers, **({"json": {"items": [ITEM]}} if method == "post" else {}))
        assert response.status_code == 401
        assert response.json() == {"detail": "missing or invalid X-API-Key header"}


def test_malformed_body_with_bad_key_is_still_401(locked):
    response = locked.post("/v1/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert response.status_code == 401


def test_right_key_passes(locked):
    assert locked.get("/v1/store", headers={"X-API-Key": "s3cret"}).status_code == 200


def test_health_and_openapi_are_open_and_openapi_declares_the_key(locked):
    assert locked.get("/healthz").status_code == 200
    assert locked.get("/readyz").status_code == 200
    doc = locked.get("/openapi.json").json()
    assert doc["components"]["securitySchemes"]["ApiKey"]["name"] == "X-API-Key"
    assert doc["paths"]["/v1/jobs"]["post"]["security"] == [{"ApiKey": []}]
    assert "security" not in doc["paths"]["/healthz"]["get"]
