"""API-level fixtures: the app in-process (ASGI) against a real Redis and the real tiny store.

No worker runs here, so algorithm requests stay queued: these tests pin validation, auth,
limits, job records and the store endpoints. End-to-end runs are in tests/integration.
"""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from api.app import create_app
from graspdb.embedded_redis import EmbeddedRedis
from graspdb.settings import Settings


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory):
    server = EmbeddedRedis(tmp_path_factory.mktemp("redis"), fsync="everysec").start()
    yield server
    server.stop()


@pytest.fixture
def make_client(redis_server, tiny_store):
    """``make_client(**settings)`` → a TestClient of an app with those settings."""
    clients = []

    def make(**overrides) -> TestClient:
        fields = {"redis_url": redis_server.url, "store": tiny_store, "wait_default": 0.0, **overrides}
        client = TestClient(create_app(Settings(**fields)))
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.close()


@pytest.fixture
def client(make_client):
    return make_client()
