"""The soak benchmark for 40 s: ``graspdb serve --workers 2`` under mixed load must end with no
error, no lost job, no restarted process and memory flat after warm-up (20 s; memory sampled every
2 s, so each of the two windows the growth compares holds three or four samples)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.integration.servers import REPO

pytestmark = pytest.mark.integration


@pytest.mark.slow(seconds=65)
def test_40_seconds_of_mixed_load_pass_the_soak_criteria(tiny_store, tmp_path):
    run = subprocess.run(
        [sys.executable, str(REPO / "bench" / "soak.py"), "--seconds", "40", "--warmup", "20", "--sample-every", "2",
         "--job-expiry", "15", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=900, cwd=REPO,
    )
    assert (tmp_path / "soak.json").exists(), run.stdout[-2000:] + run.stderr[-3000:]
    result = json.loads((tmp_path / "soak.json").read_text())
    checks = result["checks"]
    assert checks["errors"] == 0 and checks["lost"] == 0 and checks["restarts"] == 0, result["errors"]
    assert checks["requests"] > 20 and checks["batches"] > 2  # the load really ran, every kind
    assert {"classify", "retrieve", "affordance"} <= set(result["per_minute"][0]["kinds_p50_ms"])
    assert checks["max_growth"] < 0.10, result["memory_growth"]
    # every process was sampled in both windows the growth compares
    assert set(result["memory_growth"]) == {"api", "worker-1", "worker-2", "redis", "redis_used"}, result["memory_growth"]
    assert result["passed"] and run.returncode == 0, run.stdout[-2000:]
    assert (tmp_path / "soak.png").stat().st_size > 0 and "## Verdict: **pass**" in (tmp_path / "soak.md").read_text()
