"""Service fault and load test: ``python bench/service.py`` → ``docs/results/service.md`` +
``docs/results/bench_service.json``.

Runs the real parts on loopback only (Redis with AOF, prefork ``graspdb worker`` processes, the
API under uvicorn, the tiny store), in eight parts: 1 direct call of each kind (the baseline);
2 load through HTTP → Redis → Celery → worker with one and ``--clients`` clients, 1 and 2
workers; 3 worker crash mid-batch (every item completes exactly once); 4 Redis crash (503 while
down, recovery, every accepted job finishes); 5 the other fsync policy; 6 malformed uploads;
7 admission control at ``--queue-limit``; 8 the per-kind time limit; 9 (``--frames-only``, the
served store) classify on a full 640×480 frame beside the cropped scene, base64 JSON and binary
body, through the API and in-process. What each part checks: docs/methods/bench.md "bench service".
"""
from __future__ import annotations

import argparse
import base64
import json
import os
import platform
import shutil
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
    ApiProcess,
    WorkerProcess,
    heartbeats,
    service_env,
    tiny_store_path,
    wait_job,
)
from workers.jobstore import JOBS_INDEX, JobStore, results_key  # noqa: E402

RESULTS = REPO / "docs" / "results"
# Re-delivery of a dead worker's message and the stalled-job sweep: seconds here, minutes in production.
RECOVERY = {"visibility_timeout": 10, "requeue_after": 10}
GOAL_ADDED_P50_MS = 10.0
DEFAULT_FSYNC = Settings.model_fields["redis_appendfsync"].default
OTHER_FSYNC = "always" if DEFAULT_FSYNC == "everysec" else "everysec"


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
        from workers.tasks import run_handler

        spec = self.kinds[kind]
        payload = spec.to_payload(spec.request_model.model_validate(body), self.ctx)
        return json.loads(run_handler(kind, self.resources, payload))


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
    received (the completion message carrying the result, schema validation, HTTP).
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


# -- hardening: uploads, admission control, time limits ---------------------------------------

def upload_fuzz(url: str, redis_url: str, examples: int) -> dict:
    """The fuzz test's strategies against the running API; statuses and, per 201, agreement with
    the points a generated file was written from or (mutated, generated headers) another reader."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from tests.api import test_upload_fuzz as fuzz
    from workers.payloads import get_array

    client = redis_lib.Redis.from_url(redis_url)
    strategies = {
        "generated valid files": st.one_of(fuzz.ply_files, fuzz.pcd_files),
        "mutated files": fuzz.mutated(st.one_of(fuzz.ply_files, fuzz.pcd_files.filter(lambda f: b"SIZE 4 4 4" in f[0]))
                                      ).map(lambda data: (data, None)),
        "generated headers": st.builds(
            lambda kind, ply, pcd, body: (("\n".join(["ply", *ply, "end_header"]) + "\n").encode() if kind == "ply"
                                          else ("\n".join(pcd) + "\n").encode()) + body,
            st.sampled_from(["ply", "pcd"]), st.lists(fuzz.ply_lines, max_size=10), st.lists(fuzz.pcd_lines, max_size=12),
            st.binary(max_size=64)).map(lambda data: (data, None)),
    }
    out = {}
    with httpx.Client(base_url=url, timeout=60) as http:
        for name, strategy in strategies.items():
            counts = {"statuses": {}, "oracle_agrees": 0, "oracle_disagrees": 0, "examples": []}

            @settings(max_examples=examples, derandomize=True, database=None, deadline=None,
                      suppress_health_check=list(HealthCheck))
            @given(file=strategy)
            def send(file: tuple[bytes, np.ndarray | None]) -> None:
                data, points = file
                response = http.post("/v1/clouds", files={"file": ("cloud", data, "application/octet-stream")})
                status = str(response.status_code)
                counts["statuses"][status] = counts["statuses"].get(status, 0) + 1
                answer = (get_array(client, response.json()["cloud_id"]) if response.status_code == 201
                          else response.json())
                try:
                    if points is None:
                        fuzz.assert_answer(response.status_code, answer, data)
                    else:
                        np.testing.assert_array_equal(answer, points)
                    counts["oracle_agrees"] += response.status_code == 201
                except AssertionError:
                    counts["oracle_disagrees"] += 1
                    counts["examples"].append(data[:200].decode("latin-1"))
                if response.status_code >= 500:
                    counts["examples"].append(data[:200].decode("latin-1"))

            send()
            counts["statuses"] = dict(sorted(counts["statuses"].items()))
            out[name] = counts
    client.close()
    return out


def admission_control(stack: "Stack", limit: int, seconds: float, clients: int) -> dict:
    """Clients submitting faster than the workers drain, against an API bounded to ``limit`` items."""
    api = ApiProcess({**stack.env, "GRASPDB_MAX_QUEUED_ITEMS": str(limit)}, stack.root / "api-admission.log").start()
    client = redis_lib.Redis.from_url(stack.redis.url)
    before = client.zcard(JOBS_INDEX)
    statuses: dict[str, int] = {}
    retry_after: set[str] = set()
    accepted: list[str] = []
    depth: list[int] = []
    stop = threading.Event()
    lock = threading.Lock()
    single = {"items": [{"kind": "affordance", "request": affordance_request(2)}]}
    batch = {"items": [{"kind": "affordance", "request": affordance_request(1 + j)} for j in range(5)]}

    def submitter(k: int) -> None:
        with httpx.Client(base_url=api.url, timeout=30) as http:
            i = 0
            while not stop.is_set():
                body = batch if (i + k) % 4 == 0 else single
                r = http.post("/v1/jobs", json=body)
                with lock:
                    key = f"{r.status_code} ({len(body['items'])} item{'s' if len(body['items']) > 1 else ''})"
                    statuses[key] = statuses.get(key, 0) + 1
                    if r.status_code == 202:
                        accepted.append(r.json()["id"])
                    elif r.status_code == 503:
                        retry_after.add(r.headers.get("retry-after", "missing"))
                i += 1
                time.sleep(0.02)

    def sampler() -> None:
        while not stop.is_set():
            depth.append(int(client.get("graspdb:queue:items") or 0))
            time.sleep(0.05)

    threads = [threading.Thread(target=submitter, args=(k,)) for k in range(clients)] + [threading.Thread(target=sampler)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    with httpx.Client(base_url=api.url, timeout=30) as http:
        finished = [wait_job(http, j, timeout=600) for j in accepted]
    drained = time.monotonic() - t0
    records = client.zcard(JOBS_INDEX) - before
    final_depth = int(client.get("graspdb:queue:items") or 0)
    client.close()
    api.stop()
    return {
        "limit": limit, "clients": clients, "seconds": seconds, "statuses": dict(sorted(statuses.items())),
        "retry_after": sorted(retry_after), "max_depth_sampled": max(depth), "depth_samples": len(depth),
        "accepted": len(accepted), "job_records_written": records,
        "completed": sum(1 for j in finished if j["state"] == "done" and all(r and "error" not in r for r in j["results"])),
        "depth_after_drain": final_depth, "seconds_to_drain": drained,
    }


def time_limit(stack: "Stack", direct: "Direct", limit: float) -> dict:
    """A slow retrieval past a ``limit``-second retrieve limit (the runaway test's), then an ordinary item."""
    from api.clouds import decode_b64_points
    from tests.integration.test_runaway import slow_retrieve

    slow = slow_retrieve()
    n_points = len(decode_b64_points(slow["cloud"]["points_b64"], "cloud.points_b64", Settings().max_points))
    t = time.perf_counter()
    direct("retrieve", slow)
    unlimited = time.perf_counter() - t
    env = {**stack.env, "GRASPDB_ITEM_TIME_LIMITS": json.dumps({"retrieve": limit})}
    api = ApiProcess(env, stack.root / "api-timelimit.log").start()
    jobs = JobStore(redis_lib.Redis.from_url(stack.redis.url), 60)
    with httpx.Client(base_url=api.url, timeout=120) as http:
        job_id = http.post("/v1/jobs", json={"items": [{"kind": "retrieve", "request": slow},
                                                       {"kind": "affordance", "request": affordance_request(3)}]}
                           ).json()["id"]
        job = wait_job(http, job_id, timeout=300)
        inline = http.post("/v1/shapes/retrieve", json=slow, params={"wait": 60})
        after = http.post("/v1/affordance", json=affordance_request(2), params={"wait": 30})
    record = jobs.get(job_id)
    jobs.redis.close()
    api.stop()
    first, second = job["results"]
    return {
        "limit_s": limit, "request": f"`POST /v1/shapes/retrieve`, {n_points} "
                                     f"points, sample_points {slow['sample_points']}, max_exemplars "
                                     f"{slow['max_exemplars']}, max_candidates {slow['max_candidates']}",
        "direct_seconds_without_limit": unlimited,
        "first_item": (first or {}).get("error", {}).get("type", "answer"),
        "second_item_answered": bool(second and "error" not in second),
        "job_seconds_start_to_done": record.finished_at - record.started_at,
        "inline_status": inline.status_code, "next_request_status": after.status_code,
    }


# -- report -------------------------------------------------------------------------------------

def overhead_row(label: str, workers: str, seq: dict) -> str:
    """One row of the added-latency table from a sequential run's numbers (the median run of
    ``--repeat`` runs, :func:`median_run`, with every run's added median after it)."""
    added = seq["added_median_of_pairs_ms"]
    verdict = "meets" if added < GOAL_ADDED_P50_MS else "misses"
    traffic = (f"{seq['redis_commands_per_request']:.1f} | {seq['redis_connections_per_request']:.2f}"
               if "redis_commands_per_request" in seq else "– | –")
    runs = " ".join(f"{a:.1f}" for a in seq.get("runs_added_ms", [added]))
    return (f"| {label} | {workers} | {seq['pairs']} | {seq['direct']['p50_ms']:.1f} | "
            f"{seq['http']['p50_ms']:.1f} | {seq['added_p50_ms']:.1f} | **{added:.1f}** ({verdict}) | {runs} | {traffic} |")


def median_run(runs: list[dict]) -> dict:
    """Of one row's repeated :func:`paired_latency` runs, the one whose added median is the
    median (the lower middle one of an even count), with ``runs_added_ms``: every run's, in order.

    This VM's speed moves with its host between minutes, so one run of 120 pairs can land a
    millisecond either side of another; runs spread over the bench's duration show that spread,
    and the median run is the verdict's.
    """
    added = [r["added_median_of_pairs_ms"] for r in runs]
    middle = runs[int(np.argsort(added)[(len(runs) - 1) // 2])]
    return {**middle, "runs_added_ms": added}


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
    default, other = result["fsync"]["default"], result["fsync"]["other"]
    for kind, seq in result["other_fsync"].items():
        overhead_rows.append(overhead_row(f"{kind} ({other})", "1", seq))
        phase_rows.append(phase_row(f"{kind} ({other})", "1", seq))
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
    fuzz_rows = "\n".join(
        f"| {name} | {sum(f['statuses'].values())} | {f['statuses']} | "
        f"**{sum(v for k, v in f['statuses'].items() if k.startswith('5'))}** | {f['oracle_agrees']} | "
        f"**{f['oracle_disagrees']}** |" for name, f in result["upload_fuzz"].items())
    ad, tl = result["admission"], result["time_limit"]
    hr = result.get("hardening_run")
    hardening_note = ("" if hr is None else
                      f"\nThis and the next two sections were run on their own (`python bench/service.py "
                      f"--only-hardening`, {hr['date']}, load average {hr['loadavg']} after the run) on a fresh "
                      "two-worker stack; the sections above are from the full run dated at the top.\n")
    text = f"""# Service: fault and load test

`python bench/service.py` ({result['date']}, {result['machine']}; load average {result['loadavg']} before
the run; this VM's speed also varies with its host, by up to 2× between runs an hour apart, so
absolute latencies are indicative; the overhead is measured on interleaved pairs so both sides
see the same machine). Real parts on
loopback only: Redis {result['redis']} (AOF, `appendfsync {default}` — the default — unless a row
says `{other}`), `graspdb worker` processes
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
work (the endpoint's `to_payload` decode, the handler, JSON encoding) and the request over HTTP.

{OVERHEAD_HEADER.format(goal=GOAL_ADDED_P50_MS)}
{chr(10).join(overhead_rows)}

Each write a request makes to Redis costs one fsync with `appendfsync always`: a small SET took
{w['always']['p50_ms']:.2f} ms p50 ({w['always']['p95_ms']:.2f} ms p95) on this machine's disk in this run, against
{w['everysec']['p50_ms']:.2f} ms with `everysec`, and a request makes five on its path: the job
(one script: record, request, arrays and the Celery task message), the delivery's pop and its
unacknowledged-message bookkeeping, the worker's start (one script: start stamp, lease, request
and arrays), the result (one script: result, progress, lease release, the completion message).
With `always` the gateway's share therefore rises and falls with the disk's fsync latency (it
varies between runs on this shared VM); `everysec`, the default, removes it (docs/service.md,
"fsync policy").

Where an HTTP request's time goes (medians, from the job record's timestamps): *gateway in* =
sent → job record written (HTTP, validation, base64 decode, building the task message; the
record's time is stamped just before the job script, so the script itself counts in the next
leg); *queue* = written → a worker started it (the job script with the message push, delivery
to the worker and its pool process, the start script); *worker* = started → result written (the handler, the result script); *gateway out* =
result written → answer received (the completion message, which carries the result, wakes the
request; schema validation of the stored JSON; HTTP).

{PHASE_HEADER}
{chr(10).join(phase_rows)}

## Malformed uploads (fuzz)
{hardening_note}
`POST /v1/clouds` over HTTP with the fuzz test's strategies (tests/api/test_upload_fuzz.py,
derandomized, {result['args']['fuzz']} examples each): valid PLY (ascii, binary little/big endian,
extra properties, faces, CRLF) and PCD (ascii, binary, padding fields, NaN points) files; the
same files with 1–4 byte or line edits (flip, insert, delete, truncate, drop/duplicate/swap a
line, replace a header word); generated PLY and PCD headers over random bodies. A 201 is
checked against the points a generated file was written from, and for the other two against
an independent reader of the same bytes (plyfile's complete read; open3d's PCD reader).

| strategy | uploads | statuses | 5xx | 201s with the expected points | disagreements |
|---|---|---|---|---|---|
{fuzz_rows}

Before issue 11 the same kind of campaign (318 uploads) got 11 answers 500; the cases it and the
fuzz test found are regression tests (`CORPUS` in tests/api/test_cloud_files.py).

## Admission control under load

An API with `GRASPDB_MAX_QUEUED_ITEMS={ad['limit']}`; {ad['clients']} clients submitting without waiting
(one-item jobs, every fourth a 5-item batch, 20 ms apart) for {ad['seconds']:.0f} s against the
2 worker processes, which drain far slower than that.

| statuses | `Retry-After` on 503 | highest depth sampled ({ad['depth_samples']} samples) | accepted | job records written | accepted and completed | depth after drain |
|---|---|---|---|---|---|---|
| {ad['statuses']} | {', '.join(ad['retry_after'])} s | **{ad['max_depth_sampled']}** (limit {ad['limit']}) | {ad['accepted']} | {ad['job_records_written']} | **{ad['completed']}** | {ad['depth_after_drain']} |

A batch is admitted whole or refused whole: the depth check and the job record are one
Lua script (`JobStore.create`), so a refused request writes nothing (records written = accepted).

## Time limit

An API with `GRASPDB_ITEM_TIME_LIMITS={{"retrieve": {tl['limit_s']:g}}}` sent a batch of two
items: a slow retrieval ({tl['request']}; **{tl['direct_seconds_without_limit']:.1f} s** as a direct
call without a limit) and an affordance item.

| first item | job start → done s | second item (same workers) | same request inline | next request |
|---|---|---|---|---|
| `{tl['first_item']}` | {tl['job_seconds_start_to_done']:.1f} | {'answered' if tl['second_item_answered'] else '**failed**'} | {tl['inline_status']} | {tl['next_request_status']} |

The soft limit interrupts the handler in its pool process (Celery's prefork pool checks its
timers about once a second, so an item ends between the limit and a second after it); the
worker records the timeout, acknowledges the message and takes the next one.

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
`appendfsync always` an accepted job is on disk before its 202: no crash, not even of the whole
machine, loses it. With `everysec` (the default) Redis still hands each write to the kernel
before it replies, so a crash of the Redis *process* (SIGKILL above) or a clean restart loses
nothing either, except for a write that arrives while the once-a-second fsync is still running
(Redis postpones it and replies anyway); a crash of the *machine* (power, kernel) loses up to
the last second — the price of the lower latency above (`GRASPDB_REDIS_APPENDFSYNC`).
"""
    (RESULTS / "service.md").write_text(text + frame_section(result.get("frames")))


# -- 9: full frames ---------------------------------------------------------------------------

#: The candidate counts of the frame runs: the default request and the issue's large one.
FRAME_CANDIDATES = (200, 1000)


def frame_scenes(frame_seed: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """bench/classify.py's three scenes: the store's crop of a view (seed 0), of the frame's view, and a whole 640×480 frame."""
    sys.path.insert(0, str(REPO / "bench"))
    from _scene import mug_frame, mug_view

    out = {}
    for name, render, seed in (("cropped", mug_view, 0), ("cropped view", mug_view, frame_seed),
                               ("frame", mug_frame, frame_seed)):
        _, view, _ = render(seed)
        out[name] = (view.points.astype(np.float64), np.asarray(view.viewpoint, dtype=np.float64))
    return out


def frame_request(points: np.ndarray, viewpoint: np.ndarray, candidates: int, binary: bool) -> dict:
    """httpx keyword arguments of one classify request: base64 JSON, or the binary body (api/binary.py)."""
    if not binary:
        return {"json": {"cloud": {"points_b64": encode_b64_points(points), "viewpoint": viewpoint.tolist(),
                                   "frame_id": "table"}, "top_k": 10, "max_candidates": candidates}}
    return {"content": points.astype("<f4").tobytes(), "headers": {"content-type": "application/octet-stream"},
            "params": {"viewpoint": ",".join(repr(float(v)) for v in viewpoint), "frame_id": "table",
                       "request": json.dumps({"top_k": 10, "max_candidates": candidates})}}


def frame_latency(url: str, redis_url: str, direct: "Direct", points: np.ndarray, viewpoint: np.ndarray,
                  candidates: int, binary: bool, n: int) -> dict:
    """``n`` classify requests of one scene over HTTP (``?wait=60``), each after the same work in-process.

    In-process is ``Direct`` (the endpoint's decode, the handler, JSON) on the JSON body; the HTTP
    time is split by the job record's timestamps as in :func:`paired_latency`.
    """
    request = frame_request(points, viewpoint, candidates, binary)
    body = frame_request(points, viewpoint, candidates, False)["json"]
    jobs = JobStore(redis_lib.Redis.from_url(redis_url), 60)
    rows = []
    with httpx.Client(base_url=url, timeout=120) as http:
        for i in range(n + 1):  # the first warms the worker's model and the connection
            t = time.perf_counter()
            direct("classify", body)
            direct_ms = (time.perf_counter() - t) * 1e3
            params = {"wait": 60, **request.get("params", {})}
            sent = time.time()
            response = http.post("/v1/grasps/classify", params=params,
                                 **{k: v for k, v in request.items() if k != "params"})
            received = time.time()
            if response.status_code != 200:
                raise RuntimeError(f"classify: {response.status_code} {response.text[:200]}")
            record = jobs.get(jobs.redis.zrevrange(JOBS_INDEX, 0, 0)[0].decode())
            if i:
                rows.append({"direct": direct_ms, "http": (received - sent) * 1e3,
                             "gateway_in": (record.created_at - sent) * 1e3,
                             "queue": (record.started_at - record.created_at) * 1e3,
                             "worker": (record.finished_at - record.started_at) * 1e3,
                             "gateway_out": (received - record.finished_at) * 1e3})
    jobs.redis.close()
    column = {k: [r[k] for r in rows] for k in rows[0]}
    wire = len(request["content"]) if binary else len(json.dumps(request["json"]))
    return {"points": int(len(points)), "candidates": candidates, "body": "binary" if binary else "base64 JSON",
            "wire_bytes": wire, "n": len(rows),
            "http_best_ms": float(np.min(column["http"])), "http_p50_ms": float(np.median(column["http"])),
            "direct_best_ms": float(np.min(column["direct"])), "direct_p50_ms": float(np.median(column["direct"])),
            "phases_p50_ms": {k: float(np.median(column[k])) for k in ("gateway_in", "queue", "worker", "gateway_out")}}


def frames_only(args: argparse.Namespace) -> None:
    """Part 9 on a fresh one-worker stack of the served store, merged into the last full run's numbers."""
    from graspdb.settings import get_settings

    result = json.loads((RESULTS / "bench_service.json").read_text())
    store = args.store or get_settings().store_path()
    direct = Direct(store)
    scenes = frame_scenes(args.frame_seed)
    rows = []
    with Stack(Path(tempfile.mkdtemp(prefix="graspdb-bench-")) / DEFAULT_FSYNC, store, DEFAULT_FSYNC) as stack:
        for candidates in FRAME_CANDIDATES:
            for name, (points, viewpoint) in scenes.items():
                for binary in (False, True) if args.binary else (False,):
                    row = frame_latency(stack.api.url, stack.redis.url, direct, points, viewpoint, candidates, binary,
                                        args.frame_requests)
                    rows.append({"scene": name, **row})
                    print("frame:", json.dumps(rows[-1]), flush=True)
    result["frames"] = {"date": time.strftime("%Y-%m-%d"), "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()),
                        "store": str(store), "frame_seed": args.frame_seed, "rows": rows}
    before = RESULTS / "bench_service_frames_before.json"
    if before.exists():
        result["frames"]["before"] = json.loads(before.read_text())["rows"]
    write_report(result)
    print((RESULTS / "service.md").read_text())


def frame_table(rows: list[dict]) -> str:
    """Markdown rows of part 9's table."""
    return "\n".join(
        f"| {r['scene']} | {r['points']} | {r['candidates']} | {r['body']} | {r['wire_bytes'] / 1e6:.2f} | "
        f"**{r['http_best_ms']:.0f}** | {r['http_p50_ms']:.0f} | {r['direct_best_ms']:.0f} | "
        + " | ".join(f"{r['phases_p50_ms'][k]:.0f}" for k in ("gateway_in", "queue", "worker", "gateway_out")) + " |"
        for r in rows)


def frame_section(frames: dict | None) -> str:
    """The report's part 9, or nothing before it was measured."""
    if not frames:
        return ""
    ratios = []
    for c in FRAME_CANDIDATES:
        best = {(r["scene"], r["body"]): r["http_best_ms"] for r in frames["rows"] if r["candidates"] == c}
        if ("frame", "binary") in best:
            ratios.append(f"{c} candidates: the frame (binary) {best['frame', 'binary']:.0f} ms, "
                          f"{best['frame', 'binary'] / best['cropped', 'binary']:.2f}× the cropped scene's "
                          f"{best['cropped', 'binary']:.0f} ms and "
                          f"{best['frame', 'binary'] / best['cropped view', 'binary']:.2f}× its own view's crop's "
                          f"{best['cropped view', 'binary']:.0f} ms (base64 JSON: {best['frame', 'base64 JSON']:.0f} ms)")
    header = ("| scene | points | candidates | body | MB on the wire | HTTP best ms | HTTP p50 ms | in-process best ms "
              "| gateway in ms | queue ms | worker ms | gateway out ms |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    before = "" if not frames.get("before") else (
        "\nBefore (the parent commit's code, same stack, scenes and requests, measured in the same session by "
        "`--frames-only --no-binary`, `bench_service_frames_before.json`; it took no binary body):\n\n"
        f"{header}\n{frame_table(frames['before'])}\n")
    return f"""
## Full frames

`python bench/service.py --frames-only` ({frames['date']}; load average {frames['loadavg']} at the end),
one worker, the `{Path(frames['store']).name}` store. `POST /v1/grasps/classify?wait=60`, `top_k` 10, on
bench/classify.py's three scenes: *cropped* (the store's crop of a view of the mug), *frame* (the whole
640×480 frame of the store's sensor, seed {frames['frame_seed']}, the table in every pixel) and *cropped view*
(the store's crop of the frame's own view, nearer the mug); the cloud as
base64 JSON (`points_b64`) or as the binary body (`application/octet-stream`, api/binary.py). *in-process*:
the same work in this process (decode, handler, JSON). Best of {frames['rows'][0]['n']} after a warm-up;
phases are medians, as above.

{header}
{frame_table(frames['rows'])}

{'; '.join(ratios)}.
{before}"""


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
            self.workers.append(WorkerProcess(self.env, self.logs[-1], f"bench{len(self.workers) + 1}").start(timeout=180))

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


def hardening_sections(stack: "Stack", direct: "Direct", args: argparse.Namespace) -> dict:
    """Sections 6-8 (uploads, admission control, time limit) on a running stack."""
    out = {"upload_fuzz": upload_fuzz(stack.api.url, stack.redis.url, args.fuzz)}
    print("upload fuzz:", json.dumps({k: v["statuses"] for k, v in out["upload_fuzz"].items()}), flush=True)
    out["admission"] = admission_control(stack, args.queue_limit, args.admission_seconds, args.clients)
    print("admission:", json.dumps(out["admission"]), flush=True)
    out["time_limit"] = time_limit(stack, direct, 1.0)
    print("time limit:", json.dumps(out["time_limit"]), flush=True)
    return out


def hardening_only(args: argparse.Namespace) -> None:
    """Sections 6-8 on a fresh two-worker stack, merged into the last full run's numbers."""
    result = json.loads((RESULTS / "bench_service.json").read_text())
    store = tiny_store_path()
    direct = Direct(store)
    with Stack(Path(tempfile.mkdtemp(prefix="graspdb-bench-")) / DEFAULT_FSYNC, store, DEFAULT_FSYNC) as stack:
        stack.scale(2)
        result.update(hardening_sections(stack, direct, args))
    result["hardening_run"] = {"date": time.strftime("%Y-%m-%d"),
                               "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()),
                               "args": {k: getattr(args, k) for k in ("fuzz", "queue_limit", "admission_seconds",
                                                                      "clients")}}
    result["args"].update(result["hardening_run"]["args"])
    write_report(result)
    print((RESULTS / "service.md").read_text())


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
    parser.add_argument("--repeat", type=int, default=1,
                        help="with --overhead-only: rounds of every row; each row reports its median run and "
                             "every run's added median")
    parser.add_argument("--fuzz", type=int, default=300, help="uploads per fuzz strategy")
    parser.add_argument("--queue-limit", type=int, default=20, help="GRASPDB_MAX_QUEUED_ITEMS of the admission run")
    parser.add_argument("--admission-seconds", type=float, default=20, help="duration of the admission run")
    parser.add_argument("--only-hardening", action="store_true",
                        help="run sections 6-8 only and merge them into the previous bench_service.json")
    parser.add_argument("--frames-only", action="store_true",
                        help="run part 9 only (full frames, the served store) and merge it into bench_service.json")
    parser.add_argument("--frame-requests", type=int, default=3, help="requests of each frame row (best, median)")
    parser.add_argument("--frame-seed", type=int, default=1, help="seed of the full frame's scene")
    parser.add_argument("--store", type=Path, default=None, help="store of part 9 (default: the served one)")
    parser.add_argument("--no-binary", dest="binary", action="store_false",
                        help="part 9 with base64 JSON bodies only (a server without the binary body)")
    args = parser.parse_args()
    if args.repeat < 1 or (args.repeat > 1 and not args.overhead_only):
        parser.error("--repeat takes a count of at least 1 and goes with --overhead-only")
    if args.overhead_only:
        overhead_only(args)
        return
    if args.only_hardening:
        return hardening_only(args)
    if args.frames_only:
        return frames_only(args)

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
    result["fsync"] = {"default": DEFAULT_FSYNC, "other": OTHER_FSYNC}
    with Stack(tmp / DEFAULT_FSYNC, store, DEFAULT_FSYNC) as stack:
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
        result.update(hardening_sections(stack, direct, args))
        result["worker_crash"] = worker_crash(stack.api.url, stack.redis.url, stack.workers, batch, expected,
                                              stack.logs)
        print("worker crash:", json.dumps(result["worker_crash"]), flush=True)
        result["redis_crash"] = {}
        for sig in (signal.SIGKILL, signal.SIGTERM):
            result["redis_crash"][f"{DEFAULT_FSYNC}, {sig.name}"] = redis_crash(
                stack.api.url, stack.redis, affordance_body, args.redis_down, sig)
            stack.wait_for_workers()
    # The same gateway with the other fsync policy: what durability per write costs here.
    with Stack(tmp / OTHER_FSYNC, store, OTHER_FSYNC) as stack:
        result["other_fsync"] = {k: paired_latency(stack.api.url, stack.redis.url, k, bodies[k], direct,
                                                   args.requests, args.seconds) for k in kinds}
        print(f"{OTHER_FSYNC}:", json.dumps(result["other_fsync"]), flush=True)
        result["redis_crash"][f"{OTHER_FSYNC}, SIGKILL"] = redis_crash(stack.api.url, stack.redis, affordance_body,
                                                                       args.redis_down, signal.SIGKILL)
        stack.wait_for_workers()
        print("redis crashes:", json.dumps(result["redis_crash"]), flush=True)
    write_report(result)
    print((RESULTS / "service.md").read_text())


def overhead_only(args: argparse.Namespace) -> None:
    """The interleaved pairs alone (1 and 2 workers; the other fsync policy), merged into the last full run's numbers."""
    result = json.loads((RESULTS / "bench_service.json").read_text())
    store = tiny_store_path()
    direct = Direct(store)
    kinds = [k for k in ("classify", "affordance") if k in direct.kinds]
    bodies = {k: REQUESTS[k](LOAD_ARG[k]) for k in kinds}
    tmp = Path(tempfile.mkdtemp(prefix="graspdb-bench-"))
    result["overhead_run"] = {"date": time.strftime("%Y-%m-%d"), "loadavg": " ".join(f"{x:.2f}" for x in os.getloadavg()),
                              "args": vars(args)}
    result["redis_set_ms"] = {f: write_latency(tmp / f"probe-{f}", f) for f in ("always", "everysec")}
    result["fsync"] = {"default": DEFAULT_FSYNC, "other": OTHER_FSYNC}
    runs: dict[tuple[str, str], list[dict]] = {}
    for _ in range(args.repeat):  # rounds, so each row's runs are spread over the bench's duration
        with Stack(tmp / DEFAULT_FSYNC, store, DEFAULT_FSYNC) as stack:
            for n_workers in ("1", "2"):
                stack.scale(int(n_workers))
                for kind in kinds:
                    run = paired_latency(stack.api.url, stack.redis.url, kind, bodies[kind], direct, args.requests,
                                         args.seconds)
                    runs.setdefault((kind, n_workers), []).append(run)
                    print(kind, n_workers, json.dumps(run), flush=True)
        with Stack(tmp / OTHER_FSYNC, store, OTHER_FSYNC) as stack:
            for kind in kinds:
                runs.setdefault((kind, OTHER_FSYNC), []).append(paired_latency(
                    stack.api.url, stack.redis.url, kind, bodies[kind], direct, args.requests, args.seconds))
        shutil.rmtree(tmp, ignore_errors=True)  # the next round starts from empty Redis files
    for kind in kinds:
        for n_workers in ("1", "2"):
            result["load"][kind][n_workers]["sequential"] = median_run(runs[kind, n_workers])
    result["other_fsync"] = {k: median_run(runs[k, OTHER_FSYNC]) for k in kinds}
    (RESULTS / "bench_service.json").write_text(json.dumps(result, indent=1) + "\n")
    rows = [overhead_row(k, w, result["load"][k][w]["sequential"]) for k in kinds for w in ("1", "2")]
    rows += [overhead_row(f"{k} ({OTHER_FSYNC})", "1", result["other_fsync"][k]) for k in kinds]
    phases = [phase_row(k, w, result["load"][k][w]["sequential"]) for k in kinds for w in ("1", "2")]
    phases += [phase_row(f"{k} ({OTHER_FSYNC})", "1", result["other_fsync"][k]) for k in kinds]
    rounds = (f" --repeat {args.repeat}` ({args.repeat} rounds of every row, each row's columns from its median "
              "run; " if args.repeat > 1 else "` (")
    note = (f"These pairs were re-measured on {result['overhead_run']['date']} by `python bench/service.py "
            f"--overhead-only{rounds}load average {result['overhead_run']['loadavg']} before it); the rest of this "
            "page is from the last full run.")
    text = (RESULTS / "service.md").read_text()
    text = replace_table(text, "| kind | workers | pairs |", OVERHEAD_HEADER.format(goal=GOAL_ADDED_P50_MS), rows, note)
    text = replace_table(text, "| kind | workers | gateway in ms |", PHASE_HEADER, phases)
    (RESULTS / "service.md").write_text(text)
    print(text)


OVERHEAD_HEADER = ("| kind | workers | pairs | direct p50 ms | HTTP p50 ms | p50 difference ms | added, median of pairs ms "
                   "(goal < {goal:.0f}) | each run's added ms | Redis commands / request | new Redis connections / request |\n"
                   "|---|---|---|---|---|---|---|---|---|---|")
PHASE_HEADER = "| kind | workers | gateway in ms | queue ms | worker ms | gateway out ms |\n|---|---|---|---|---|---|"


def replace_table(text: str, starts: str, header: str, rows: list[str], note: str = "") -> str:
    """``text`` with the markdown table whose header line starts with ``starts`` replaced (``note`` after it)."""
    lines = text.split("\n")
    first = next(i for i, line in enumerate(lines) if line.startswith(starts))
    last = first
    while last < len(lines) and lines[last].startswith("|"):
        last += 1
    if note and last + 1 < len(lines) and lines[last + 1].startswith("These pairs were re-measured"):
        del lines[last:last + 2]  # the previous re-measurement's note
    block = [header, *rows] + (["", note] if note else [])
    return "\n".join(lines[:first] + block + lines[last:])


if __name__ == "__main__":
    main()
