"""``graspdb serve`` as ``make run`` starts it: embedded Redis, a worker, the API, supervised."""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time

import httpx
import pytest

from graspdb.embedded_redis import free_port
from models_store.store import MANIFEST
from tests.integration.servers import REPO, alive, wait_serving
from tests.integration.test_classify_service import CLOUD
from tests.integration.test_service import request

pytestmark = pytest.mark.integration


def started(log_path) -> dict[str, list[int]]:
    """``{child name: [pid, …]}`` from the supervisor's log, in start order."""
    pids: dict[str, list[int]] = {}
    for name, pid in re.findall(r"started (\S+) \(pid (\d+)\)", log_path.read_text()):
        pids.setdefault(name, []).append(int(pid))
    return pids


def start_serve(tmp_path, store, **settings: str) -> tuple[subprocess.Popen, str, object]:
    """``graspdb serve`` on ``store`` with only these ``GRASPDB_*`` settings: (process, URL, log path)."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPDB_")}
    env.update(GRASPDB_STORE=str(store), GRASPDB_REDIS_DIR=str(tmp_path / "redis"), GRASPDB_PORT=str(port),
               **{f"GRASPDB_{k.upper()}": v for k, v in settings.items()})
    log = tmp_path / "serve.log"
    serve = subprocess.Popen([sys.executable, "-m", "graspdb", "serve"], env=env, cwd=REPO,
                             stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    return serve, f"http://127.0.0.1:{port}", log


@pytest.mark.slow(seconds=25)
def test_serve_runs_everything_restarts_a_dead_worker_and_stops_on_ctrl_c(tiny_store, tmp_path):
    serve, url, log = start_serve(tmp_path, tiny_store)
    try:
        wait_serving(url, serve, log)
        answer = httpx.post(url + "/v1/affordance", json=request(3), params={"wait": 30}, timeout=60)
        assert answer.status_code == 200, answer.text
        assert len(answer.json()["probabilities"]) == 3

        first_worker = started(log)["worker-1"][0]
        os.killpg(first_worker, signal.SIGKILL)
        deadline = time.monotonic() + 30
        while len(started(log).get("worker-1", [])) < 2:
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        again = httpx.post(url + "/v1/affordance", json=request(2), params={"wait": 60}, timeout=90)
        assert again.status_code == 200, again.text
    finally:
        serve.send_signal(signal.SIGINT)  # what Ctrl-C sends
        serve.wait(60)
    assert serve.returncode == 0
    children = [pid for pids in started(log).values() for pid in pids]
    assert len(children) >= 4  # redis, worker, api, restarted worker
    assert not any(alive(pid) for pid in children)
    with pytest.raises(httpx.TransportError):
        httpx.get(url + "/healthz", timeout=1)


@pytest.mark.slow(seconds=60)
def test_serve_answers_while_the_store_builds_serves_classify_before_plan_then_all_without_a_restart(tiny_store,
                                                                                                    tmp_path):
    # make run on a fresh machine: no usable store yet. The API is up at once, /readyz reports
    # the build's stage, plan is refused with 503 + Retry-After naming the build while classify
    # is already served by the same worker (the forests are in); once the build is done plan is
    # served too, by the same processes. The store is the tiny one with its manifest and its
    # fusion stage taken away, so the build (resumed, as `make run` resumes one) refits only that
    # stage (~20 s), the last one, which plan reads.
    store = tmp_path / "store"
    shutil.copytree(tiny_store, store)
    (store / MANIFEST).unlink()
    shutil.rmtree(store / "fusion")
    serve, url, log = start_serve(tmp_path, store, profile="tiny")
    try:
        wait_serving(url, serve, log)
        ready = httpx.get(url + "/readyz", timeout=10)
        assert ready.status_code == 503, ready.text
        assert ready.json()["build"]["state"] == "building"
        assert ready.json()["build"]["stage"] in ("objects", "forests", "affordance", "prototypes", "fusion")
        assert httpx.get(url + "/docs", timeout=10).status_code == 200
        refused = httpx.post(url + "/v1/grasps/plan", json={"cloud": CLOUD}, params={"wait": 30}, timeout=60)
        assert refused.status_code == 503, refused.text
        assert "being built" in refused.json()["detail"] and int(refused.headers["Retry-After"]) > 0

        classified = httpx.post(url + "/v1/grasps/classify", json={"cloud": CLOUD, "top_k": 3}, params={"wait": 60},
                                timeout=90)
        assert classified.status_code == 200, classified.text
        assert len(classified.json()["grasps"]) == 3
        during = httpx.get(url + "/readyz", timeout=10).json()
        assert during["build"]["stage"] == "fusion" and "classify" in during["serving"], during
        assert "plan" not in during["serving"]

        deadline = time.monotonic() + 600
        while httpx.get(url + "/readyz", timeout=10).status_code != 200:
            assert serve.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
            time.sleep(1)
        answer = httpx.post(url + "/v1/grasps/plan", json={"cloud": CLOUD, "top_k": 3}, params={"wait": 60},
                            timeout=90)
        assert answer.status_code == 200, answer.text
        assert len(answer.json()["grasps"]) == 3
        assert len(started(log)["api"]) == 1 and len(started(log)["worker-1"]) == 1  # no restart
    finally:
        serve.send_signal(signal.SIGINT)
        serve.wait(60)
    assert serve.returncode == 0
