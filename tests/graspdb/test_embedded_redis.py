"""The embedded Redis: loopback, AOF on, no eviction; data written before a SIGKILL survives."""
from __future__ import annotations

import signal

import redis

from graspdb.embedded_redis import EmbeddedRedis


def test_data_survives_a_crash_and_restart(tmp_path):
    # everysec would keep it too, except for a write that lands while a background fsync runs
    server = EmbeddedRedis(tmp_path, fsync="always").start()
    try:
        client = redis.Redis.from_url(server.url)
        client.set("accepted-job", "42")
        config = client.config_get("*")
        assert config["appendonly"] == "yes" and config["appendfsync"] == "always"
        assert config["maxmemory-policy"] == "noeviction"
        assert config["bind"] == "127.0.0.1"
        server.stop(sig=signal.SIGKILL)
        server.start()
        assert redis.Redis.from_url(server.url).get("accepted-job") == b"42"
    finally:
        server.stop()
    assert server.process.poll() is not None
