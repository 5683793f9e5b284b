"""Service fault and load test: ``python bench/service.py`` → ``docs/results/service.md`` + ``.json``.

Runs the real parts on loopback: a Redis server (AOF, ``appendfsync always``), ``graspdb
worker`` processes, and the API under uvicorn, against the tiny store.

1. **Direct call**: the affordance function as the worker runs it (decode, predict, encode),
   in-process — the baseline the gateway and queue add to.
2. **Load** (bounded: ``--requests`` per run, ``--seconds`` at most): a small
   ``POST /v1/affordance`` through HTTP → Redis → Celery → worker, answered inline; latency with
   one client (the overhead) and throughput with ``--clients`` concurrent clients, for 1 and 2
   worker processes.
3. **Worker crash**: a batch of ``--batch`` items; every worker SIGKILLed (process group, pool
   included) mid-batch, then restarted; every item must complete, each exactly once and in order.
4. **Redis crash**: Redis SIGKILLed while clients keep submitting; the API must answer 503 while
   it is down, recover by itself once Redis is back, and every job it accepted (202) must finish.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from api.clouds import decode_b64_points  # noqa: E402
from graspdb.embedded_redis import EmbeddedRedis  # noqa: E402
from tests.integration.servers import (  # noqa: E402
    ApiProcess, WorkerProcess, heartbeats, service_env, tiny_store_path, wait_job,
)
from tests.integration.test_service import POINTS, request  # noqa: E402

RESULTS = REPO / "docs" / "results"
RECOVERY = {"visibility_timeout": 10, "requeue_after": 10}


def percentiles(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p95_ms": float(np.percentile(a, 95)),
            "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean())}


def direct_latency(store: Path, n: int) -> dict:
    """The affordance handler called in-process, as the worker calls it (no HTTP, no queue)."""
    from models_store.store import Store
    from workers.resources import Resources
    from workers.tasks import run_handler

    resources = Resources(Store.open(store))
    body = request(4)
    payload = {
        "object_points": decode_b64_points(body["object"]["points_b64"], "object.points_b64", 10**6),
        "history": body["history"],
        "query_points": np.asarray(body["query_points"]),
        "frame_id": body["object"]["frame_id"],
    }
    run_handler("affordance", resources, payload)  # model load, not timed
    times = []
    for _ in range(n):
        t = time.perf_counter()
        result = run_handler("affordance", resources, payload)
        json.dumps(result)
        times.append((time.perf_counter() - t) * 1e3)
    assert "error" not in result, result
    return percentiles(times)


def http_load(url: str, clients: int, n_requests: int, max_seconds: float) -> dict:
    """``n_requests`` small affordance requests from ``clients`` threads (stops at ``max_seconds``)."""
    body = request(4)
    deadline = time.monotonic() + max_seconds
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    lock = threading.Lock()
    per_client = n_requests // clients

    def run_client(_):
        with httpx.Client(base_url=url, timeout=60) as http:
            for _ in range(per_client):
                if time.monotonic() > deadline:
                    return
                t = time.perf_counter()
                status = http.post("/v1/affordance", json=body, params={"wait": 30}).status_code
                elapsed = (time.perf_counter() - t) * 1e3
                with lock:
                    statuses[status] = statuses.get(status, 0) + 1
                    if status == 200:
                        latencies.append(elapsed)

    with httpx.Client(base_url=url) as http:  # warm-up: connections, model load in the pool
        for _ in range(5):
            http.post("/v1/affordance", json=body, params={"wait": 30})
    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(run_client, range(clients)))
    wall = time.perf_counter() - t0
    out = percentiles(latencies)
    out.update(clients=clients, seconds=wall, requests_per_s=len(latencies) / wall,
               statuses={str(k): v for k, v in sorted(statuses.items())})
    return out


def worker_crash(url: str, workers: list[WorkerProcess], n_items: int, log_paths: list[Path]) -> dict:
    """Kill every worker mid-batch with SIGKILL, restart them, check every item exactly once."""
    sizes = [1 + i % 8 for i in range(n_items)]
    with httpx.Client(base_url=url, timeout=60) as http:
        job_id = http.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": request(s)} for s in sizes]}).json()["id"]
        while http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"] < n_items // 5:
            time.sleep(0.02)
        for w in workers:
            w.kill()
        t_kill = time.monotonic()
        done_at_kill = http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"]
        time.sleep(1.0)
        done_while_dead = http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"]
        for w in workers:
            w.start()
        job = wait_job(http, job_id, timeout=300)
        recovered = time.monotonic() - t_kill
    results = job["results"]
    deduplicated = sum(p.read_text().count("already recorded") for p in log_paths)
    return {
        "items": n_items,
        "done_when_killed": done_at_kill,
        "done_one_second_later": done_while_dead,
        "completed": job["progress"]["done"],
        "state": job["state"],
        "results_match_their_items": all(
            r is not None and "error" not in r and len(r["probabilities"]) == s for r, s in zip(results, sizes)),
        "errors": sum(1 for r in results if r is None or "error" in r),
        "redeliveries_deduplicated": deduplicated,
        "seconds_from_kill_to_all_done": recovered,
    }


def redis_crash(url: str, server: EmbeddedRedis, down_seconds: float) -> dict:
    """Keep submitting while Redis is SIGKILLed and restarted; check 503s, recovery, no lost job."""
    accepted: list[str] = []
    statuses: dict[int, int] = {}
    ready_codes: list[tuple[float, int]] = []
    stop = threading.Event()
    body = {"items": [{"kind": "affordance", "request": request(2)}]}

    def submitter():
        with httpx.Client(base_url=url, timeout=30) as http:
            while not stop.is_set():
                try:
                    r = http.post("/v1/jobs", json=body)
                except httpx.TransportError:
                    statuses[-1] = statuses.get(-1, 0) + 1
                    continue
                statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                if r.status_code == 202:
                    accepted.append(r.json()["id"])
                time.sleep(0.05)

    def prober(t0):
        with httpx.Client(base_url=url, timeout=10) as http:
            while not stop.is_set():
                ready_codes.append((time.monotonic() - t0, http.get("/readyz").status_code))
                time.sleep(0.1)

    t0 = time.monotonic()
    threads = [threading.Thread(target=submitter), threading.Thread(target=prober, args=(t0,))]
    for t in threads:
        t.start()
    time.sleep(2.0)
    accepted_before = len(accepted)
    server.stop(sig=9)
    t_down = time.monotonic() - t0
    time.sleep(down_seconds)
    server.start()
    t_up = time.monotonic() - t0
    deadline = time.monotonic() + 60
    while not (ready_codes and ready_codes[-1][0] > t_up and ready_codes[-1][1] == 200):
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)
    first_ready = next((t for t, c in ready_codes if t > t_up and c == 200), None)
    time.sleep(2.0)
    stop.set()
    for t in threads:
        t.join()
    with httpx.Client(base_url=url, timeout=30) as http:
        finished = [wait_job(http, j, timeout=300) for j in accepted]
    return {
        "accepted_before_crash": accepted_before,
        "accepted_total": len(accepted),
        "completed": sum(1 for j in finished if j["state"] == "done" and j["results"][0] and "error" not in j["results"][0]),
        "lost": sum(1 for j in finished if j["state"] != "done"),
        "submit_statuses": {str(k): v for k, v in sorted(statuses.items())},
        "readyz_503_while_down": sum(1 for t, c in ready_codes if t_down < t < t_up and c == 503),
        "readyz_200_while_down": sum(1 for t, c in ready_codes if t_down + 0.2 < t < t_up and c == 200),
        "redis_down_seconds": t_up - t_down,
        "seconds_from_redis_start_to_ready": None if first_ready is None else first_ready - t_up,
    }


def write_report(result: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "service.json").write_text(json.dumps(result, indent=1))
    d = result["direct"]
    rows = []
    for key in ("1_worker", "2_workers"):
        for mode in ("sequential", "concurrent"):
            r = result["load"][key][mode]
            rows.append(f"| {key.replace('_', ' ')} | {r['clients']} | {r['n']} | {r['requests_per_s']:.1f} | "
                        f"{r['p50_ms']:.1f} | {r['p95_ms']:.1f} | {r['p99_ms']:.1f} | {r['statuses']} |")
    overhead = {k: result["load"][k]["sequential"]["p50_ms"] - d["p50_ms"] for k in ("1_worker", "2_workers")}
    wc, rc = result["worker_crash"], result["redis_crash"]
    text = f"""# Service: fault and load test

`python bench/service.py` ({result['date']}, {result['machine']}; load average before the run
{result['loadavg']}). Real parts on loopback: Redis {result['redis']} (AOF, `appendfsync always`),
`graspdb worker` processes (prefork, 1 pool process each), the API under uvicorn (1 process), the
`tiny` store. The machine is shared with other jobs, so absolute numbers are indicative.

**Request used**: `POST /v1/affordance?wait=30` with a {result['request']['points']}-point object
cloud (`points_b64`), one history entry and 4 query points — the affordance request stands in
for the small classify request, which does not exist yet.

## Load

Direct call of the same handler in-process (decode, predict, encode; no HTTP, no queue):
p50 {d['p50_ms']:.1f} ms, p95 {d['p95_ms']:.1f} ms ({d['n']} calls).

| workers | clients | requests | req/s | p50 ms | p95 ms | p99 ms | statuses |
|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}

Added by gateway + queue at p50 (sequential, one client): **{overhead['1_worker']:.1f} ms** with 1
worker, **{overhead['2_workers']:.1f} ms** with 2 (goal < 15 ms): HTTP + validation + base64
decode + job record and payload written to Redis (fsync'd) + Celery publish + worker delivery
+ result write + pub/sub wake-up of the waiting request.

## Worker killed mid-batch (SIGKILL)

A batch of {wc['items']} items; every worker process group SIGKILLed when {wc['done_when_killed']}
were done (one second later still {wc['done_one_second_later']}: nobody else was working), then
restarted. Result: {wc['completed']}/{wc['items']} completed, state `{wc['state']}`, every result
the answer to its own item: **{wc['results_match_their_items']}** ({wc['errors']} errors);
re-deliveries that found their item already recorded and were dropped: {wc['redeliveries_deduplicated']}.
All done {wc['seconds_from_kill_to_all_done']:.1f} s after the kill (the in-flight item comes back
after the visibility timeout, {RECOVERY['visibility_timeout']} s in this run; 300 s by default).

## Redis killed mid-load (SIGKILL) and restarted

Clients kept submitting one-item jobs every 50 ms. Redis was down {rc['redis_down_seconds']:.1f} s:
`/readyz` answered 503 {rc['readyz_503_while_down']} times and 200 {rc['readyz_200_while_down']} times
while it was down; submissions got {rc['submit_statuses']} (503 = refused, nothing accepted).
The API was ready again {rc['seconds_from_redis_start_to_ready']:.1f} s after Redis restarted, by
itself. Jobs accepted (202): {rc['accepted_total']}; completed: **{rc['completed']}**; lost:
**{rc['lost']}** (AOF with fsync on every write: an accepted job is on disk before its 202).
"""
    (RESULTS / "service.md").write_text(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=200, help="requests per load run")
    parser.add_argument("--seconds", type=float, default=60, help="time bound of each load run")
    parser.add_argument("--clients", type=int, default=4, help="concurrent clients of the concurrent run")
    parser.add_argument("--batch", type=int, default=60, help="items in the worker-crash batch")
    parser.add_argument("--redis-down", type=float, default=3.0, help="seconds Redis stays down")
    args = parser.parse_args()

    import tempfile

    store = tiny_store_path()
    tmp = Path(tempfile.mkdtemp(prefix="graspdb-bench-"))
    result = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
              "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()), "request": {"points": len(POINTS)}}
    result["direct"] = direct_latency(store, 200)
    redis = EmbeddedRedis(tmp / "redis").start()
    result["redis"] = redis.argv[0]
    env = service_env(redis.url, store, **RECOVERY)
    logs = [tmp / "worker1.log", tmp / "worker2.log"]
    workers = [WorkerProcess(env, logs[0], "bench1").start()]
    api = ApiProcess(env, tmp / "api.log").start()
    try:
        result["load"] = {}
        for key in ("1_worker", "2_workers"):
            if key == "2_workers":
                workers.append(WorkerProcess(env, logs[1], "bench2").start())
            result["load"][key] = {
                "sequential": http_load(api.url, 1, args.requests, args.seconds),
                "concurrent": http_load(api.url, args.clients, args.requests, args.seconds),
            }
        result["worker_crash"] = worker_crash(api.url, workers, args.batch, logs)
        result["redis_crash"] = redis_crash(api.url, redis, args.redis_down)
        assert heartbeats(redis.url), "workers did not reconnect after the Redis restart"
    finally:
        api.stop()
        for w in workers:
            w.stop()
        redis.stop()
    write_report(result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
