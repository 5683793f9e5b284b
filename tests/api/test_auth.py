"""Optional API key: 401 with no data when missing or wrong; health and docs stay open."""
from __future__ import annotations

import pytest

from tests.api.test_jobs import ITEM


@pytest.fixture
def locked(make_client):
    return make_client(api_key="s3cret")


PROTECTED = [
    ("get", "/v1/store", {}),
    ("get", "/v1/store/objects", {}),
    ("get", "/v1/jobs", {}),
    ("post", "/v1/jobs", {"json": {"items": [ITEM]}}),
    ("post", "/v1/affordance", {"json": ITEM["request"]}),
    ("post", "/v1/clouds", {"files": {"file": ("c.ply", b"ply\n")}}),
    ("get", "/v1/jobs/" + "0" * 32, {}),
    ("delete", "/v1/jobs/" + "0" * 32, {}),
]


@pytest.mark.parametrize("headers", [{}, {"X-API-Key": "wrong"}, {"X-API-Key": ""}, {"X-API-Key": "s3cret "}])
def test_missing_or_wrong_key_is_401_without_data(locked, headers):
    before = locked.get("/v1/jobs", headers={"X-API-Key": "s3cret"}).json()["total"]
    for method, path, kwargs in PROTECTED:
        response = locked.request(method.upper(), path, headers=headers, **kwargs)
        assert response.status_code == 401, (method, path)
        assert response.json() == {"detail": "missing or invalid X-API-Key header"}
        assert response.headers["www-authenticate"] == "X-API-Key"
    assert locked.get("/v1/jobs", headers={"X-API-Key": "s3cret"}).json()["total"] == before  # nothing queued


def test_malformed_body_with_bad_key_is_still_401(locked):
    response = locked.post("/v1/jobs", content=b"{not json", headers={"content-type": "application/json"})
    assert response.status_code == 401


def test_right_key_passes(locked):
    assert locked.get("/v1/store", headers={"X-API-Key": "s3cret"}).status_code == 200
    queued = locked.post("/v1/jobs", json={"items": [ITEM]}, headers={"X-API-Key": "s3cret"})
    assert queued.status_code == 202


def test_without_a_configured_key_no_header_is_needed(client):
    assert client.get("/v1/store").status_code == 200
    assert "securitySchemes" not in client.get("/openapi.json").json().get("components", {})


def test_health_and_openapi_are_open_and_openapi_declares_the_key(locked):
    assert locked.get("/healthz").status_code == 200
    assert locked.get("/readyz").status_code == 200
    doc = locked.get("/openapi.json").json()
    assert doc["components"]["securitySchemes"]["ApiKey"]["name"] == "X-API-Key"
    assert doc["paths"]["/v1/jobs"]["post"]["security"] == [{"ApiKey": []}]
    assert "security" not in doc["paths"]["/healthz"]["get"]
