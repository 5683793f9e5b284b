"""Fixtures of the worker tests: a real Redis per module."""
from __future__ import annotations

import pytest
import redis

from graspdb.embedded_redis import EmbeddedRedis


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    """A client of a fresh Redis server of this test module."""
    with EmbeddedRedis(tmp_path_factory.mktemp("redis"), fsync="everysec") as server:
        c = redis.Redis.from_url(server.url)
        yield c
        c.close()
