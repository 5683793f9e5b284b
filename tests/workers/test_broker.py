"""Task messages built for the job script: what send_task would have pushed, and runnable."""
from __future__ import annotations

import base64
import json
import subprocess
import time

import pytest
import redis

from graspdb.embedded_redis import EmbeddedRedis, redis_binary
from graspdb.settings import Settings
from workers.broker import QUEUE, TASK_NAME, MessageStock, task_messages
from workers.celery_app import enqueue, make_celery


@pytest.fixture(scope="module")
def broker(tmp_path_factory):
    with EmbeddedRedis(tmp_path_factory.mktemp("redis"), fsync="everysec") as server:
        settings = Settings(redis_url=server.url, item_time_limits={"retrieve": 7.0})
        client = redis.Redis.from_url(server.url)
        yield settings, make_celery(settings), client
        client.close()


def decoded(message: bytes) -> dict:
    """The parts of a kombu message a worker acts on (ids, tags and origin are per message)."""
    doc = json.loads(message)
    args, kwargs, _ = json.loads(base64.b64decode(doc["body"]))
    h = doc["headers"]
    return {"task": h["task"], "args": args, "kwargs": kwargs, "timelimit": h["timelimit"],
            "content-type": doc["content-type"], "routing_key": doc["properties"]["delivery_info"]["routing_key"],
            "id_is_correlation": h["id"] == doc["properties"]["correlation_id"]}


def test_captured_messages_are_the_ones_send_task_pushes_and_nothing_is_sent(broker):
    settings, celery, client = broker
    client.delete(QUEUE)
    captured = task_messages(celery, settings, "job-1", ["affordance", "retrieve"], [0, 1])
    assert client.llen(QUEUE) == 0
    assert [key for key, _ in captured] == [QUEUE, QUEUE]
    enqueue(celery, settings, "job-1", ["affordance", "retrieve"], [0, 1])
    published = client.lrange(QUEUE, 0, -1)[::-1]  # LPUSH: oldest last
    assert [decoded(m) for _, m in captured] == [decoded(m) for m in published]
    first, second = (decoded(m) for _, m in captured)
    assert first["task"] == TASK_NAME and first["args"] == ["job-1", 0] and second["args"] == ["job-1", 1]
    assert second["timelimit"] == [17.0, 7.0]  # hard, soft: the kind's own limit plus the grace


def test_a_broker_url_kombu_routes_to_its_own_transport_gets_no_capture(tmp_path):
    """redis+socket:// picks kombu's transport whatever the app asks: the caller publishes instead."""
    sock = tmp_path / "redis.sock"
    server = subprocess.Popen([redis_binary(), "--port", "0", "--unixsocket", str(sock), "--save", ""],
                              stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10
        while not sock.exists():
            assert time.monotonic() < deadline, "redis-server did not open its socket"
            time.sleep(0.05)
        settings = Settings(redis_url=f"redis+socket://{sock}")
        assert task_messages(make_celery(settings), settings, "job-2", ["affordance"], [0]) is None
    finally:
        server.terminate()
        server.wait()


def test_the_stock_hands_out_each_prebuilt_message_once_with_its_job_id(broker):
    settings, celery, client = broker
    client.delete(QUEUE)
    stock = MessageStock(celery, settings)
    empty_id, none = stock.take("affordance")
    assert none is None and len(empty_id) == 32
    stock.refill("affordance")
    job_id, messages = stock.take("affordance")
    assert job_id != empty_id and [decoded(m)["args"] for _, m in messages] == [[job_id, 0]]
    assert stock.take("affordance")[1] is None  # taken once
    stock.refill("retrieve")
    assert stock.take("affordance")[1] is None and stock.take("retrieve")[1] is not None  # per kind
    assert client.llen(QUEUE) == 0  # built, never sent
