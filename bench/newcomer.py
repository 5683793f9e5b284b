"""A newcomer's first minutes, measured from a fresh clone (issue 28): ``docs/results/newcomer.md``.

The README's two commands in a ``git clone`` of this repository's HEAD (a temporary directory):
``make run`` — timed from the command to the virtualenv installed, the API answering, each stage
of the default store's build, the first classify answer and the first plan answer — then Ctrl-C
and ``make test`` in the same clone (its tiny store built inside the run, as on CI).

Usage: ``python bench/newcomer.py [--no-test] [--profile small]``
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from _report import OUT  # bench/ is on sys.path when a script runs
from _scene import mug_view

from api.clouds import encode_b64_points
from graspdb.embedded_redis import free_port

REPO = Path(__file__).resolve().parent.parent
RESULT = OUT / "newcomer.json"


class Run:
    """``make run`` in ``clone``: its process group and the times it reached each milestone."""

    def __init__(self, clone: Path, env: dict[str, str], url: str):
        self.clone, self.url = clone, url
        self.log = clone.parent / "make_run.log"
        self.t0 = time.monotonic()
        self.process = subprocess.Popen(["make", "run"], cwd=clone, env=env, stdout=open(self.log, "wb"),
                                        stderr=subprocess.STDOUT, start_new_session=True)
        self.times: dict[str, float] = {}

    def mark(self, name: str) -> None:
        if name not in self.times:
            self.times[name] = round(time.monotonic() - self.t0, 1)
            print(f"{self.times[name]:7.1f} s  {name}", flush=True)

    def alive(self) -> None:
        if self.process.poll() is not None:
            raise SystemExit(f"make run exited ({self.process.returncode}):\n{self.log.read_text()[-3000:]}")

    def readiness(self) -> dict | None:
        try:
            return httpx.get(self.url + "/readyz", timeout=5).json()
        except (httpx.HTTPError, ValueError):
            return None

    def ask(self, path: str, body: dict) -> bool:
        """Whether ``path`` answered 200 now (503: not built yet)."""
        try:
            return httpx.post(self.url + path, json=body, params={"wait": 120}, timeout=180).status_code == 200
        except httpx.HTTPError:
            return False

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGINT)  # what Ctrl-C sends to the terminal's group
            self.process.wait(120)


def follow(run: Run, cloud: dict, limit: float) -> None:
    """Poll until the first plan answer, marking the install, the API, each build stage and the answers."""
    installed = run.clone / ".venv" / ".installed"
    while "first plan answer" not in run.times:
        run.alive()
        if time.monotonic() - run.t0 > limit:
            raise SystemExit(f"no plan answer within {limit:.0f} s:\n{run.log.read_text()[-3000:]}")
        if installed.exists():
            run.mark("installed (what the service runs)")
        ready = run.readiness()
        if ready is None:
            time.sleep(0.5)
            continue
        run.mark("API answers (/readyz)")
        if ready.get("build"):
            run.mark(f"build: {ready['build']['stage']}")
        serving = ready.get("serving") or []
        complete = ready.get("store", "").startswith("ok")
        if "first classify answer" not in run.times and ("classify" in serving or complete):
            if run.ask("/v1/grasps/classify", {"cloud": cloud, "top_k": 5}):
                run.mark("first classify answer")
        if complete and run.ask("/v1/grasps/plan", {"cloud": cloud, "top_k": 5}):
            run.mark("store complete")
            run.mark("first plan answer")
        time.sleep(0.5)


def pip_sources() -> list[str]:
    """Where pip takes packages from on this machine (its configured indexes and wheel directories)."""
    configured = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True).stdout
    return [line.strip() for line in configured.splitlines() if "index" in line or "find-links" in line]


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="small", help="GRASPDB_PROFILE of make run (default: the default)")
    parser.add_argument("--no-test", action="store_true", help="skip make test")
    parser.add_argument("--limit", type=float, default=1800, help="seconds to wait for the first plan answer")
    args = parser.parse_args()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout.strip()
    _, view, _ = mug_view(0)
    cloud = {"points_b64": encode_b64_points(view.points), "viewpoint": view.viewpoint.tolist(), "frame_id": "table"}
    result = {"commit": head, "profile": args.profile, "machine": platform.machine(), "cores": os.cpu_count(),
              "python": platform.python_version(), "pip_sources": pip_sources(), "load_before": load()}
    with tempfile.TemporaryDirectory(prefix="graspdb-newcomer-") as tmp:
        clone = Path(tmp) / "graspdb"
        subprocess.run(["git", "clone", "--quiet", str(REPO), str(clone)], check=True)
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPDB_") and k != "VIRTUAL_ENV"}
        port = free_port()
        env |= {"GRASPDB_PORT": str(port), "GRASPDB_REDIS_DIR": str(Path(tmp) / "redis"),
                "GRASPDB_PROFILE": args.profile}
        run = Run(clone, env, f"http://127.0.0.1:{port}")
        try:
            follow(run, cloud, args.limit)
        finally:
            run.stop()
        result["make_run"] = run.times
        if not args.no_test:
            t0 = time.monotonic()
            test = subprocess.run(["make", "test"], cwd=clone, env={k: v for k, v in env.items()
                                                                    if not k.startswith("GRASPDB_")},
                                  capture_output=True, text=True)
            result["make_test"] = {"seconds": round(time.monotonic() - t0, 1), "returncode": test.returncode,
                                   "summary": test.stdout.strip().splitlines()[-1] if test.stdout.strip() else ""}
            print(f"make test: {result['make_test']}", flush=True)
    result["load_after"] = load()
    RESULT.write_text(json.dumps(result, indent=1) + "\n")
    (OUT / "newcomer.md").write_text(report(result))
    print(report(result))


def report(r: dict) -> str:
    run = r["make_run"]
    lines = ["# A newcomer's first minutes", "",
             f"`python bench/newcomer.py` on commit {r['commit']}: a `git clone` into an empty temporary "
             f"directory, then the README's commands there; {r['machine']}, {r['cores']} cores, Python {r['python']}, "
             f"load average {r['load_before']} before and {r['load_after']} after. pip's sources here: "
             f"{'; '.join(f'`{x}`' for x in r['pip_sources']) or 'PyPI'} (local wheel directories: nothing is "
             "downloaded; a machine that downloads from PyPI adds its download time to the install). "
             f"`make run` built the `{r['profile']}` store.", "",
             "| `make run`: seconds from the command to | s |", "|---|---|"]
    lines += [f"| {name} | {seconds} |" for name, seconds in run.items()]
    if "make_test" in r:
        t = r["make_test"]
        lines += ["", f"`make test` in the same clone (ruff, lint-imports, pytest on 2 workers; the tiny store "
                  f"built inside the run): **{t['seconds']} s**, exit {t['returncode']} (`{t['summary']}`)."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
