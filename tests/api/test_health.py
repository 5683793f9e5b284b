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


def test_a_partial_store_serves_each_kind_once_its_stage_is_built_and_all_when_complete(make_client, tiny_store,
                                                                                      tmp_path):
    # make run while the build's fusion stage runs: classify is served, plan is refused with 503,
    # Retry-After, the stage it waits for and the build's progress; once the build writes the
    # complete manifest the same app serves plan and is ready.
    import json
    import shutil

    from models_store.build_status import write_status
    from models_store.store import MANIFEST, write_json_atomic
    from tests.api.test_plan import CLOUD

    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy)
    complete = json.loads((copy / MANIFEST).read_text())
    partial = complete | {"complete": False, "models": {k: v for k, v in complete["models"].items() if k != "fusion"},
                          "files": {f: h for f, h in complete["files"].items() if not f.startswith("fusion/")}}
    write_json_atomic(copy / MANIFEST, partial)
    write_status(copy, "building", "fusion", 3, 4)
    client = make_client(store=copy)

    ready = client.get("/readyz")
    assert ready.status_code == 503
    assert ready.json()["store"].startswith("partial") and ready.json()["build"]["stage"] == "fusion"
    assert sorted(ready.json()["serving"]) == ["affordance", "classify", "prototypes", "retrieve", "segment"]
    refused = client.post("/v1/grasps/plan", json={"cloud": CLOUD}, params={"wait": 0})
    assert refused.status_code == 503 and int(refused.headers["Retry-After"]) > 0
    assert "stage 'fusion' not built yet" in refused.json()["detail"] and "being built" in refused.json()["detail"]
    assert client.post("/v1/grasps/classify", json={"cloud": CLOUD}, params={"wait": 0}).status_code == 202
    batch = client.post("/v1/jobs", json={"items": [{"kind": "classify", "request": {"cloud": CLOUD}},
                                                    {"kind": "plan", "request": {"cloud": CLOUD}}]})
    assert batch.status_code == 503  # a batch waits for every stage its items read

    write_json_atomic(copy / MANIFEST, complete)
    write_status(copy, "done", "manifest", 4, 4)
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["serving"] is None and ready.json()["build"] is None
    assert client.post("/v1/grasps/plan", json={"cloud": CLOUD}, params={"wait": 0}).status_code == 202
