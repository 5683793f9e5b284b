"""Session fixtures: the real tiny store, a real Redis, a real Celery worker process and the
API served by uvicorn over loopback HTTP (see ``servers.py``)."""
from __future__ import annotations

import httpx
import pytest

from graspdb.embedded_redis import EmbeddedRedis
from tests.integration.servers import ApiProcess, WorkerProcess, service_env

# Re-delivery and the stalled-job sweep are minutes in production; seconds here so the
# crash tests finish quickly.
FAST_RECOVERY = {"visibility_timeout": 6, "requeue_after": 6, "wait_default": 10}


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory):
    server = EmbeddedRedis(tmp_path_factory.mktemp("redis")).start()
    yield server
    server.stop()


@pytest.fixture(scope="session")
def env(redis_server, tiny_store):
    return service_env(redis_server.url, tiny_store, **FAST_RECOVERY)


@pytest.fixture(scope="session")
def worker(env, tmp_path_factory):
    process = WorkerProcess(env, tmp_path_factory.mktemp("logs") / "worker.log", "w1").start()
    yield process
    process.stop()


@pytest.fixture(scope="session")
def api(env, worker, tmp_path_factory):
    process = ApiProcess(env, tmp_path_factory.mktemp("logs") / "api.log").start()
    yield process
    process.stop()


@pytest.fixture
def http(api):
    with httpx.Client(base_url=api.url, timeout=60) as client:
        yield client
