"""/healthz and /readyz: ready only with a verified store and a reachable broker."""
from __future__ import annotations

from graspdb.embedded_redis import free_port


def test_ready_with_store_and_redis(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["broker"] == "ok" and ready.json()["store"].startswith("ok")


def test_not_ready_without_redis_and_job_calls_are_503(make_client):
    client = make_client(redis_url=f"redis://127.0.0.1:{free_port()}/0")
    ready = client.get("/readyz")
    assert ready.status_code == 503
    assert ready.json()["broker"].startswith("unreachable")
    assert client.get("/healthz").status_code == 200
    response = client.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": {"object": {"points": [[0, 0, 0]]}}}]})
    assert response.status_code == 503
    assert "retry-after" in response.headers


def test_not_ready_with_a_tampered_store(make_client, tiny_store, tmp_path):
    import shutil

    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy)
    mesh = next((copy / "objects").glob("*/mesh.ply"))
    mesh.write_bytes(mesh.read_bytes() + b"\n")
    ready = make_client(store=copy).get("/readyz")
    assert ready.status_code == 503
    assert "checksum mismatch" in ready.json()["store"]


def test_readyz_counts_workers_with_a_fresh_heartbeat(client, redis_server):
    import time

    import redis

    from workers.celery_app import HEARTBEAT_TTL, WORKERS_KEY

    r = redis.Redis.from_url(redis_server.url)
    r.delete(WORKERS_KEY)
    assert client.get("/readyz").json()["workers"] == 0
    now = time.time()
    r.zadd(WORKERS_KEY, {"w1@lab": now, "w2@lab": now - 1, "gone@lab": now - HEARTBEAT_TTL - 5})
    assert client.get("/readyz").json()["workers"] == 2
    assert r.zscore(WORKERS_KEY, "gone@lab") is None  # pruned
    r.delete(WORKERS_KEY)
