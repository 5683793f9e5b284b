"""``graspdb serve`` as ``make run`` starts it: embedded Redis, a worker, the API, supervised."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import httpx
import pytest

from graspdb.embedded_redis import free_port
from tests.integration.servers import REPO, alive, wait_serving
from tests.integration.test_service import request

pytestmark = pytest.mark.integration


def started(log_path) -> dict[str, list[int]]:
    """``{child name: [pid, …]}`` from the supervisor's log, in start order."""
    pids: dict[str, list[int]] = {}
    for name, pid in re.findall(r"started (\S+) \(pid (\d+)\)", log_path.read_text()):
        pids.setdefault(name, []).append(int(pid))
    return pids


def test_serve_runs_everything_restarts_a_dead_worker_and_stops_on_ctrl_c(tiny_store, tmp_path):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPDB_")}
    env.update(GRASPDB_STORE=str(tiny_store), GRASPDB_REDIS_DIR=str(tmp_path / "redis"), GRASPDB_PORT=str(port))
    log = tmp_path / "serve.log"
    serve = subprocess.Popen([sys.executable, "-m", "graspdb", "serve"], env=env, cwd=REPO,
                             stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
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
