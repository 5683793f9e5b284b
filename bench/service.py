"""Service fault and load test: ``python bench/service.py`` → ``docs/results/service.md`` +
``docs/results/bench_service.json``.

Runs the real parts on loopback only: a Redis server (AOF, ``appendfsync always``), ``graspdb
worker`` processes (prefork, one pool process each), the API under uvicorn, the tiny store.

1. **Direct call** of each kind, in-process, as the worker runs it (the endpoint's
   ``to_payload`` decode, the handler, JSON encoding): the baseline the gateway and queue add to.
2. **Load** (bounded: ``--requests`` per run and ``--seconds`` at most): a small request through
   HTTP → Redis → Celery → worker, answered inline (``?wait=30``), one client (the overhead) and
   ``--clients`` concurrent clients (the throughput), with 1 and with 2 worker processes. Kinds:
   ``classify`` (a 60×60-pixel view of a 6 cm box, 10 template origins, top 5) when that kind is
   registered, and ``affordance`` (the cheapest handler, so the gateway's share shows best).
3. **Worker crash**: a batch of ``--batch`` items (both kinds, alternating); every worker
   process group SIGKILLed mid-batch, then restarted. Every item must complete exactly once,
   each result the same answer the direct call gives for that item.
4. **Redis crash**: Redis stopped while clients keep submitting (SIGKILL with ``appendfsync
   always``; SIGTERM and SIGKILL with ``everysec``) and restarted; the API must answer 503 while
   it is down, recover by itself once Redis is back, and every job it accepted (202) must finish.
5. **everysec**: the one-client overhead again with Redis fsyncing once a second instead of on
   every write, to show what per-write durability costs on this machine's disk.
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the `graspdb` command sets it for the worker

import httpx  # noqa: E402
import numpy as np  # noqa: E402
import redis as redis_lib  # noqa: E402

from api.app import load_kinds  # noqa: E402
from graspdb.embedded_redis import EmbeddedRedis  # noqa: E402
from graspdb.settings import Settings  # noqa: E402
from graspdb.wire import encode_b64_points  # noqa: E402
from tests.integration.servers import (  # noqa: E402
    ApiProcess, WorkerProcess, heartbeats, service_env, tiny_store_path, wait_job,
)
from workers.jobstore import JOBS_INDEX, JobStore, results_key  # noqa: E402

RESULTS = REPO / "docs" / "results"
# Re-delivery of a dead worker's message and the stalled-job sweep: seconds here, minutes in production.
RECOVERY = {"visibility_timeout": 10, "requeue_after": 10}
GOAL_ADDED_P50_MS = 10.0


# -- the requests ------------------------------------------------------------------------------

def affordance_request(n_query: int) -> dict:
    """A box top (12 × 4 cm, 5 mm grid) with one held attempt; ``n_query`` points scored."""
    x, y = np.meshgrid(np.arange(0, 0.12 + 1e-9, 0.005), np.arange(0, 0.04 + 1e-9, 0.005))
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, 0.05)], axis=1)
    return {
        "object": {"points_b64": encode_b64_points(points), "frame_id": "tray_link"},
        "history": [{"position": points.mean(axis=0).tolist(), "force": [0.0, 0.0, -2.0],
                     "torque": [0.0, 0.0, 0.0], "success": True}],
        "query_points": points[:n_query].tolist(),
    }


def classify_request(top_k: int) -> dict:
    """A 6 cm box on the table seen at 60×60 pixels (~3,500 points); 10 origins; ``top_k`` grasps."""
    from tests.scenes import box_view

    points, eye = box_view(pixels=60)
    return {"cloud": {"points_b64": encode_b64_points(points), "viewpoint": eye.tolist(), "frame_id": "table"},
            "top_k": top_k, "max_candidates": 10}


REQUESTS = {"classify": classify_request, "affordance": affordance_request}
LOAD_ARG = {"classify": 5, "affordance": 4}  # the small request of each kind


def describe(kind: str, body: dict) -> str:
    cloud = body.get("cloud") or body.get("object")
    n = len(np.frombuffer(base64.b64decode(cloud["points_b64"]), "<f4")) // 3
    if kind == "classify":
        return f"`POST /v1/grasps/classify`, {n} points (`points_b64`), `max_candidates` 10, `top_k` {body['top_k']}"
    return f"`POST /v1/affordance`, {n} object points (`points_b64`), 1 attempt, {len(body['query_points'])} query points"


# -- direct calls -------------------------------------------------------------------------------

class Direct:
    """Each kind's work as the worker does it, in this process: decode, handler, JSON."""

    def __init__(self, store: Path):
        from models_store.store import Store
        from workers.resources import Resources

        self.kinds, _ = load_kinds()
        self.resources = Resources(Store.open(store))
        self.ctx = SimpleNamespace(settings=Settings(), redis=None)

    def __call__(self, kind: str, body: dict) -> dict:
        from workers.tasks import run_handler, to_jsonable

        spec = self.kinds[kind]
        payload = spec.to_payload(spec.request_model.model_validate(body), self.ctx)
        return json.loads(json.dumps(to_jsonable(run_handler(kind, self.resources, payload)), allow_nan=False))


def percentiles(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p95_ms": float(np.percentile(a, 95)),
            "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean())}


# -- load ---------------------------------------------------------------------------------------

def paired_latency(url: str, redis_url: str, kind: str, body: dict, direct: "Direct",
                   n: int, max_seconds: float) -> dict:
    """One client: ``n`` pairs of (direct call, the same request over HTTP), interleaved so both
    see the same machine load; the HTTP time split by the job record's timestamps.

    Phases of a request (server clocks, same machine): *gateway in* = request sent → job
    created (HTTP, validation, decode, job record written); *queue* = job created → worker
    started it (enqueue, publish, delivery, the worker's reads); *worker* = started → result
    written (load payload, handler, result write); *gateway out* = result written → answer
    received (pub/sub wake-up, results read, response validation, HTTP).
    """
    path = direct.kinds[kind].path
    jobs = JobStore(redis_lib.Redis.from_url(redis_url), 60)
    rows: list[dict] = []
    deadline = time.monotonic() + max_seconds
    with httpx.Client(base_url=url, timeout=60) as http:
        for _ in range(3):  # warm-up: connection, the worker's model load
            http.post(path, json=body, params={"wait": 30})
        traffic_before = redis_traffic(jobs.redis)
        while len(rows) < n and time.monotonic() < deadline:
            t = time.perf_counter()
            direct(kind, body)
            direct_ms = (time.perf_counter() - t) * 1e3
            sent = time.time()
            response = http.post(path, json=body, params={"wait": 30})
            received = time.time()
            if response.status_code != 200:
                raise RuntimeError(f"{path}: {response.status_code} {response.text[:200]}")
            record = jobs.get(jobs.redis.zrevrange(JOBS_INDEX, 0, 0)[0].decode())
            rows.append({"direct": direct_ms, "http": (received - sent) * 1e3,
                         "gateway_in": (record.created_at - sent) * 1e3,
                         "queue": (record.started_at - record.created_at) * 1e3,
                         "worker": (record.finished_at - record.started_at) * 1e3,
                         "gateway_out": (received - record.finished_at) * 1e3})
    traffic = {k: v - traffic_before[k] for k, v in redis_traffic(jobs.redis).items()}
    jobs.redis.close()
    column = {k: [r[k] for r in rows] for k in rows[0]}
    return {
        "pairs": len(rows),
        "direct": percentiles(column["direct"]),
        "http": percentiles(column["http"]),
        "added_p50_ms": float(np.percentile(column["http"], 50) - np.percentile(column["direct"], 50)),
        "added_median_of_pairs_ms": float(np.median(np.subtract(column["http"], column["direct"]))),
        "phases_p50_ms": {k: float(np.median(column[k])) for k in ("gateway_in", "queue", "worker", "gateway_out")},
        # this loop's own reads (ZREVRANGE + the job's HGETALL, HLEN) are not the request's
        "redis_commands_per_request": (traffic["commands"] - 3 * len(rows)) / len(rows),
        "redis_connections_per_request": traffic["connections"] / len(rows),
    }


def redis_traffic(client: redis_lib.Redis) -> dict[str, int]:
    """Commands Redis has executed (scripts' inner calls included) and connections it has accepted."""
    commands = sum(v["calls"] for v in client.info("commandstats").values())
    return {"commands": commands, "connections": int(client.info("stats")["total_connections_received"])}


def http_load(url: str, path: str, body: dict, clients: int, n_requests: int, max_seconds: float) -> dict:
    """``n_requests`` POSTs of ``body`` from ``clients`` threads, each waiting inline for its answer."""
    deadline = time.monotonic() + max_seconds
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    lock = threading.Lock()

    def run_client(_):
        with httpx.Client(base_url=url, timeout=60) as http:
            for _ in range(n_requests // clients):
                if time.monotonic() > deadline:
                    return
                t = time.perf_counter()
                status = http.post(path, json=body, params={"wait": 30}).status_code
                elapsed = (time.perf_counter() - t) * 1e3
                with lock:
                    statuses[status] = statuses.get(status, 0) + 1
                    if status == 200:
                        latencies.append(elapsed)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(run_client, range(clients)))
    wall = time.perf_counter() - t0
    out = percentiles(latencies)
    out.update(clients=clients, seconds=wall, requests_per_s=len(latencies) / wall,
               statuses={str(k): v for k, v in sorted(statuses.items())})
    return out


# -- faults -------------------------------------------------------------------------------------

def worker_crash(url: str, redis_url: str, workers: list[WorkerProcess], items: list[dict],
                 expected: list[dict], logs: list[Path]) -> dict:
    """SIGKILL every worker (process group: pool included) mid-batch, restart, check every item once."""
    n = len(items)
    before = sum(p.read_text().count("already recorded") for p in logs if p.exists())
    with httpx.Client(base_url=url, timeout=60) as http:
        job_id = http.post("/v1/jobs", json={"items": items}).json()["id"]
        while http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"] < n // 4:
            time.sleep(0.02)
        for w in workers:
            w.kill()
        t_kill = time.monotonic()
        done_at_kill = http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"]
        time.sleep(2.0)
        done_while_dead = http.get(f"/v1/jobs/{job_id}").json()["progress"]["done"]
        for w in workers:
            w.start()
        job = wait_job(http, job_id, timeout=300)
        recovered = time.monotonic() - t_kill
    client = redis_lib.Redis.from_url(redis_url)
    stored = client.hlen(results_key(job_id))
    client.close()
    results = job["results"]
    return {
        "items": n,
        "kinds": sorted({i["kind"] for i in items}),
        "workers_killed": len(workers),
        "done_when_killed": done_at_kill,
        "done_two_seconds_later": done_while_dead,
        "completed": job["progress"]["done"],
        "result_fields_stored": stored,
        "state": job["state"],
        "identical_to_direct_call": sum(1 for r, e in zip(results, expected) if r == e),
        "errors": sum(1 for r in results if r is None or "error" in r),
        "redeliveries_dropped_as_already_recorded":
            sum(p.read_text().count("already recorded") for p in logs if p.exists()) - before,
        "seconds_from_kill_to_all_done": recovered,
    }


def redis_crash(url: str, server: EmbeddedRedis, body: dict, down_seconds: float, sig: int) -> dict:
    """Keep submitting while Redis is stopped with ``sig`` and restarted; check 503s, recovery,
    and that no accepted job is lost."""
    accepted: list[str] = []
    statuses: dict[str, int] = {}
    ready_codes: list[tuple[float, float, int]] = []  # (sent, answered, status), s since t0
    stop = threading.Event()
    lock = threading.Lock()

    def count(key: str) -> None:
        with lock:
            statuses[key] = statuses.get(key, 0) + 1

    def submitter():
        with httpx.Client(base_url=url, timeout=30) as http:
            while not stop.is_set():
                try:
                    r = http.post("/v1/jobs", json={"items": [{"kind": "affordance", "request": body}]})
                except httpx.TransportError:
                    count("transport error")
                    continue
                count(str(r.status_code))
                if r.status_code == 202:
                    with lock:
                        accepted.append(r.json()["id"])
                time.sleep(0.05)

    def prober(t0):
        with httpx.Client(base_url=url, timeout=10) as http:
            while not stop.is_set():
                sent = time.monotonic() - t0
                status = http.get("/readyz").status_code
                ready_codes.append((sent, time.monotonic() - t0, status))
                time.sleep(0.1)

    t0 = time.monotonic()
    threads = [threading.Thread(target=submitter) for _ in range(2)] + [threading.Thread(target=prober, args=(t0,))]
    for t in threads:
        t.start()
    time.sleep(2.0)
    accepted_before = len(accepted)
    server.stop(sig=sig)
    t_down = time.monotonic() - t0
    time.sleep(down_seconds)
    t_start = time.monotonic() - t0  # from here Redis may answer again
    server.start()
    t_up = time.monotonic() - t0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(t > t_up and c == 200 for _, t, c in ready_codes):
        time.sleep(0.1)
    first_ready = next((t for _, t, c in ready_codes if t > t_up and c == 200), None)
    time.sleep(2.0)
    stop.set()
    for t in threads:
        t.join()
    with httpx.Client(base_url=url, timeout=30) as http:
        finished = [wait_job(http, j, timeout=300) for j in accepted]
    while_down = [c for sent, answered, c in ready_codes if t_down < sent and answered < t_start]
    return {
        "accepted_before_crash": accepted_before,
        "accepted_total": len(accepted),
        "completed": sum(1 for j in finished if j["state"] == "done" and j["results"][0] and "error" not in j["results"][0]),
        "lost": sum(1 for j in finished if j["state"] != "done"),
        "submit_statuses": dict(sorted(statuses.items())),
        "readyz_while_down": {str(c): while_down.count(c) for c in sorted(set(while_down))},
        "redis_down_seconds": t_start - t_down,
        "seconds_from_redis_start_to_ready": None if first_ready is None else first_ready - t_up,
    }


# -- report -------------------------------------------------------------------------------------

def overhead_row(label: str, workers: str, seq: dict) -> str:
    """One row of the added-latency table from a sequential run's numbers."""
    added = seq["added_median_of_pairs_ms"]
    verdict = "meets" if added < GOAL_ADDED_P50_MS else "misses"
    traffic = (f"{seq['redis_commands_per_request']:.1f} | {seq['redis_connections_per_request']:.2f}"
               if "redis_commands_per_request" in seq else "– | –")
    return (f"| {label} | {workers} | {seq['pairs']} | {seq['direct']['p50_ms']:.1f} | "
            f"{seq['http']['p50_ms']:.1f} | {seq['added_p50_ms']:.1f} | **{added:.1f}** ({verdict}) | {traffic} |")


def phase_row(label: str, workers: str, seq: dict) -> str:
    """One row of the per-phase p50 table."""
    ph = seq["phases_p50_ms"]
    return f"| {label} | {workers} | {ph['gateway_in']:.1f} | {ph['queue']:.1f} | {ph['worker']:.1f} | {ph['gateway_out']:.1f} |"


def write_report(result: dict) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "bench_service.json").write_text(json.dumps(result, indent=1) + "\n")
    load_rows, overhead_rows, phase_rows = [], [], []
    for kind, per_kind in result["load"].items():
        for workers in ("1", "2"):
            seq, conc = per_kind[workers]["sequential"], per_kind[workers]["concurrent"]
            h = seq["http"]
            load_rows.append(f"| {kind} | {workers} | 1 | {h['n']} | {1e3 / h['mean_ms']:.1f} | "
                             f"{h['p50_ms']:.1f} | {h['p95_ms']:.1f} | {h['p99_ms']:.1f} | all 200 |")
            load_rows.append(f"| {kind} | {workers} | {conc['clients']} | {conc['n']} | {conc['requests_per_s']:.1f} | "
                             f"{conc['p50_ms']:.1f} | {conc['p95_ms']:.1f} | {conc['p99_ms']:.1f} | {conc['statuses']} |")
            overhead_rows.append(overhead_row(kind, workers, seq))
            phase_rows.append(phase_row(kind, workers, seq))
    for kind, seq in result["everysec"].items():
        overhead_rows.append(overhead_row(f"{kind} (everysec)", "1", seq))
        phase_rows.append(phase_row(f"{kind} (everysec)", "1", seq))
    crash_rows = []
    for name, rc in result["redis_crash"].items():
        crash_rows.append(
            f"| {name} | {rc['redis_down_seconds']:.1f} | {rc['readyz_while_down']} | {rc['submit_statuses']} | "
            f"{rc['seconds_from_redis_start_to_ready']:.1f} | {rc['accepted_total']} | {rc['completed']} | "
            f"**{rc['lost']}** |")
    requests = "\n".join(f"- {kind}: {text}" for kind, text in result["requests"].items())
    missing = "" if "classify" in result["load"] else (
        "\n**The classify kind was not registered when this ran**: only affordance is measured.\n")
    wc, w = result["worker_crash"], result["redis_set_ms"]
    rerun = "" if "overhead_run" not in result else (
        f" These pairs (and the one-client rows of the load table) were re-measured on {result['overhead_run']['date']} "
        f"by `python bench/service.py --overhead-only` (load average {result['overhead_run']['loadavg']} before it), "
        "after the gateway's waits moved to one job-events subscription per API process and the worker's reads "
        "before an item to one round trip.")
    text = f"""# Service: fault and load test

`python bench/service.py` ({result['date']}, {result['machine']}; load average {result['loadavg']} before
the run: **the machine was shared with other jobs**, so absolute latencies are indicative; the
overhead is measured on interleaved pairs so both sides see the same load). Real parts on
loopback only: Redis {result['redis']} (AOF, `appendfsync always` — the default — unless a row
says `everysec`), `graspdb worker` processes
(prefork, one pool process each), one uvicorn API process, the `tiny` store. Bounded: at most
{result['args']['requests']} requests and {result['args']['seconds']:.0f} s per load run. Raw numbers: `bench_service.json`.
{missing}
Requests (small, answered inline with `?wait=30`):
{requests}

## Load

| kind | workers | clients | requests | req/s | p50 ms | p95 ms | p99 ms | statuses |
|---|---|---|---|---|---|---|---|---|
{chr(10).join(load_rows)}

With one client, req/s is 1000 / mean latency (the client also makes the direct call of each
pair in between). {result['args']['clients']} clients against 1 worker queue behind it: the
worker is the bottleneck, so latency grows with the queue and throughput stays the worker's;
a second worker process takes the second core — on this 2-core machine shared with the API,
Redis, the clients and other jobs.

## What the gateway and queue add

One client, {result['args']['requests']} interleaved pairs: the direct in-process call of the same
work (the endpoint's `to_payload` decode, the handler, JSON encoding) and the request over HTTP.{rerun}

| kind | workers | pairs | direct p50 ms | HTTP p50 ms | p50 difference ms | added, median of pairs ms (goal < {GOAL_ADDED_P50_MS:.0f}) | Redis commands / request | new Redis connections / request |
|---|---|---|---|---|---|---|---|---|
{chr(10).join(overhead_rows)}

Each write a request makes to Redis costs one fsync with `appendfsync always`: a small SET took
{w['always']['p50_ms']:.2f} ms p50 ({w['always']['p95_ms']:.2f} ms p95) on this machine's disk in this run, against
{w['everysec']['p50_ms']:.2f} ms with `everysec`, and a request makes about six on its path (the job
record, the Celery publish, the delivery and its unacknowledged-message bookkeeping, the job's start
stamp, the result). So with the default the gateway's share rises and falls with the disk's
fsync latency (it varies between runs on this shared VM); `everysec` removes it.

Where an HTTP request's time goes (medians, from the job record's timestamps): *gateway in* =
sent → job record written (HTTP, validation, base64 decode, the fsync'd transaction); *queue* =
written → a worker started it (enqueue, Celery publish, delivery, the worker's first reads);
*worker* = started → result written (payload load, the handler, the result script); *gateway
out* = result written → answer received (pub/sub wake-up, results read, response validation, HTTP).

| kind | workers | gateway in ms | queue ms | worker ms | gateway out ms |
|---|---|---|---|---|---|
{chr(10).join(phase_rows)}

## Worker killed mid-batch (SIGKILL)

A batch of {wc['items']} items ({' and '.join(wc['kinds'])}, alternating; each item a different request).
All {wc['workers_killed']} worker process groups were SIGKILLed when {wc['done_when_killed']} items were done
(two seconds later still {wc['done_two_seconds_later']}: nobody was working), then restarted.

- completed: **{wc['completed']}/{wc['items']}**, state `{wc['state']}`; result fields stored in the
  job record: {wc['result_fields_stored']} (one per item: none reported twice);
- results identical to the direct call of their own item: **{wc['identical_to_direct_call']}/{wc['items']}**
  ({wc['errors']} errors);
- re-deliveries that found their item already recorded and were dropped: {wc['redeliveries_dropped_as_already_recorded']};
- all done {wc['seconds_from_kill_to_all_done']:.1f} s after the kill: the item in flight comes back
  after the visibility timeout ({RECOVERY['visibility_timeout']} s in this run, 300 s by default;
  `GRASPDB_VISIBILITY_TIMEOUT`).

## Redis stopped mid-load and restarted

Two clients kept submitting one-item affordance jobs every 50 ms, a third polled `/readyz` every
100 ms; Redis was stopped (SIGKILL: a crash; SIGTERM: a clean restart, as `docker compose
restart` or systemd do) and restarted {result['args']['redis_down']:.0f} s later on the same port
and AOF. *Lost* = accepted with 202, then unknown or never finished.

| fsync, stop | down s | `/readyz` asked and answered while down | submissions | ready again after restart, s | accepted | completed | lost |
|---|---|---|---|---|---|---|---|
{chr(10).join(crash_rows)}

While Redis is down the API answers 503 with `Retry-After` (nothing is accepted) and `/readyz`
503; it recovers by itself, without a restart, within a second of Redis being back. With
`appendfsync always` (the default) an accepted job is on disk before its 202: no crash, not
even of the whole machine, loses it. With `everysec` Redis still hands each write to the
kernel before it replies, so a crash of the Redis *process* (SIGKILL above) or a clean restart
loses nothing either, except for a write that arrives while the once-a-second fsync is still
running (Redis postpones it and replies anyway); a crash of the *machine* (power, kernel) loses
up to the last second — the price of the lower latency above (`GRASPDB_REDIS_APPENDFSYNC`).
"""
    (RESULTS / "service.md").write_text(text)


def write_latency(root: Path, fsync: str, n: int = 300) -> dict:
    """One small SET's round trip to a Redis with this fsync policy: what each write on a
    request's path costs here."""
    with EmbeddedRedis(root, fsync=fsync) as server:
        client = redis_lib.Redis.from_url(server.url)
        times = []
        for i in range(n):
            t = time.perf_counter()
            client.set("probe", i)
            times.append((time.perf_counter() - t) * 1e3)
        client.close()
    return percentiles(times)


class Stack:
    """Redis (with the given fsync policy), ``graspdb worker`` processes and the API, on loopback."""

    def __init__(self, root: Path, store: Path, fsync: str):
        self.root, self.store = root, store
        self.redis = EmbeddedRedis(root / "redis", fsync=fsync)
        self.workers: list[WorkerProcess] = []
        self.logs: list[Path] = []

    def __enter__(self) -> "Stack":
        self.redis.start()
        words = subprocess.run([self.redis.argv[0], "--version"], capture_output=True, text=True).stdout.split()
        self.version = f"`{self.redis.argv[0]}` ({next((w for w in words if w.startswith('v=')), '?')})"
        self.env = service_env(self.redis.url, self.store, **RECOVERY)
        self.scale(1)
        self.api = ApiProcess(self.env, self.root / "api.log").start()
        return self

    def scale(self, n: int) -> None:
        while len(self.workers) < n:
            self.logs.append(self.root / f"worker{len(self.workers) + 1}.log")
            self.workers.append(WorkerProcess(self.env, self.logs[-1], f"bench{len(self.workers) + 1}").start())

    def wait_for_workers(self, timeout: float = 30) -> None:
        """Every worker's heartbeat is back (after a Redis restart)."""
        deadline = time.monotonic() + timeout
        while len(heartbeats(self.redis.url)) < len(self.workers):
            assert time.monotonic() < deadline, "workers did not reconnect after the Redis restart"
            time.sleep(0.5)

    def __exit__(self, *exc) -> None:
        self.api.stop()
        for w in self.workers:
            w.stop()
        self.redis.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=120, help="requests per load run")
    parser.add_argument("--seconds", type=float, default=60, help="time bound of each load run")
    parser.add_argument("--clients", type=int, default=4, help="concurrent clients of the concurrent run")
    parser.add_argument("--batch", type=int, default=60, help="items in the worker-crash batch (≥ 50)")
    parser.add_argument("--redis-down", type=float, default=3.0, help="seconds Redis stays down")
    parser.add_argument("--overhead-only", action="store_true",
                        help="re-measure only the interleaved pairs (what the gateway and queue add, and where "
                             "the time goes) and update those numbers in bench_service.json and service.md")
    args = parser.parse_args()
    if args.overhead_only:
        overhead_only(args)
        return

    store = tiny_store_path()
    direct = Direct(store)
    kinds = [k for k in ("classify", "affordance") if k in direct.kinds]
    bodies = {k: REQUESTS[k](LOAD_ARG[k]) for k in kinds}
    result = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
              "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()), "args": vars(args),
              "requests": {k: describe(k, b) for k, b in bodies.items()}}

    # The crash batch: kinds alternating, each item its own request, with its expected answer.
    batch = []
    for i in range(args.batch):
        kind = kinds[i % len(kinds)]
        arg = 1 + (i // len(kinds)) % (8 if kind == "affordance" else 6)
        batch.append({"kind": kind, "request": REQUESTS[kind](arg)})
    expected = [direct(item["kind"], item["request"]) for item in batch]

    tmp = Path(tempfile.mkdtemp(prefix="graspdb-bench-"))
    result["redis_set_ms"] = {f: write_latency(tmp / f"probe-{f}", f) for f in ("always", "everysec")}
    affordance_body = bodies.get("affordance") or affordance_request(LOAD_ARG["affordance"])
    with Stack(tmp / "always", store, "always") as stack:
        result["redis"] = stack.version
        load: dict = {k: {} for k in kinds}
        for n_workers in ("1", "2"):
            stack.scale(int(n_workers))
            for kind in kinds:
                path = direct.kinds[kind].path
                load[kind][n_workers] = {
                    "sequential": paired_latency(stack.api.url, stack.redis.url, kind, bodies[kind], direct,
                                                 args.requests, args.seconds),
                    "concurrent": http_load(stack.api.url, path, bodies[kind], args.clients, args.requests,
                                            args.seconds),
                }
                print(kind, n_workers, "worker(s):", json.dumps(load[kind][n_workers]), flush=True)
        result["load"] = load
        result["worker_crash"] = worker_crash(stack.api.url, stack.redis.url, stack.workers, batch, expected,
                                              stack.logs)
        print("worker crash:", json.dumps(result["worker_crash"]), flush=True)
        result["redis_crash"] = {"always, SIGKILL": redis_crash(stack.api.url, stack.redis, affordance_body,
                                                                args.redis_down, signal.SIGKILL)}
        stack.wait_for_workers()
    # The same gateway with fsync once a second: what durability per write costs here.
    with Stack(tmp / "everysec", store, "everysec") as stack:
        result["everysec"] = {k: paired_latency(stack.api.url, stack.redis.url, k, bodies[k], direct,
                                                args.requests, args.seconds) for k in kinds}
        print("everysec:", json.dumps(result["everysec"]), flush=True)
        for name, sig in (("everysec, SIGTERM", signal.SIGTERM), ("everysec, SIGKILL", signal.SIGKILL)):
            result["redis_crash"][name] = redis_crash(stack.api.url, stack.redis, affordance_body,
                                                      args.redis_down, sig)
            stack.wait_for_workers()
        print("redis crashes:", json.dumps(result["redis_crash"]), flush=True)
    write_report(result)
    print((RESULTS / "service.md").read_text())


def overhead_only(args: argparse.Namespace) -> None:
    """The interleaved pairs alone (1 and 2 workers; ``everysec``), merged into the last full run's numbers."""
    result = json.loads((RESULTS / "bench_service.json").read_text())
    store = tiny_store_path()
    direct = Direct(store)
    kinds = [k for k in ("classify", "affordance") if k in direct.kinds]
    bodies = {k: REQUESTS[k](LOAD_ARG[k]) for k in kinds}
    tmp = Path(tempfile.mkdtemp(prefix="graspdb-bench-"))
    result["overhead_run"] = {"date": time.strftime("%Y-%m-%d"), "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()),
                              "args": vars(args)}
    result["redis_set_ms"] = {f: write_latency(tmp / f"probe-{f}", f) for f in ("always", "everysec")}
    with Stack(tmp / "always", store, "always") as stack:
        for n_workers in ("1", "2"):
            stack.scale(int(n_workers))
            for kind in kinds:
                result["load"][kind][n_workers]["sequential"] = paired_latency(
                    stack.api.url, stack.redis.url, kind, bodies[kind], direct, args.requests, args.seconds)
                print(kind, n_workers, json.dumps(result["load"][kind][n_workers]["sequential"]), flush=True)
    with Stack(tmp / "everysec", store, "everysec") as stack:
        result["everysec"] = {k: paired_latency(stack.api.url, stack.redis.url, k, bodies[k], direct,
                                                args.requests, args.seconds) for k in kinds}
    write_report(result)
    print((RESULTS / "service.md").read_text())


if __name__ == "__main__":
    main()
