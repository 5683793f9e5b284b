"""Run child processes, restart the ones that die, stop them all on Ctrl-C / SIGTERM.

``graspdb serve`` uses it for the embedded Redis, the workers and the API. A child that exits
while the supervisor is not stopping is restarted after a back-off (0.5 s doubling to 30 s,
reset once it has stayed up for a minute), so a crash loop does not spin the CPU. Children run
in their own session — Ctrl-C in the terminal reaches only the supervisor, which then stops
them in reverse start order (API first, Redis last) with SIGTERM, and SIGKILL after a grace
period.
"""
from __future__ import annotations

import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from typing import Callable

from graspdb.embedded_redis import die_with_parent

log = logging.getLogger("graspdb.serve")

BACKOFF_START = 0.5
BACKOFF_MAX = 30.0
STABLE_AFTER = 60.0


@dataclass
class Child:
    """One supervised command."""

    name: str
    argv: list[str]
    env: dict[str, str] | None = None
    ready: Callable[[], None] | None = None  # blocks until the first start is usable
    process: subprocess.Popen | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff: float = BACKOFF_START
    restart_at: float | None = None
    history: list[int] = field(default_factory=list)  # exit codes, for the log and tests
    one_shot: bool = False  # a job, not a service: done when it exits 0, restarted (resumed) otherwise
    finished: bool = False

    def start(self) -> None:
        self.process = subprocess.Popen(
            self.argv,
            env=self.env,
            preexec_fn=die_with_parent,
            start_new_session=True,
        )
        self.started_at = time.monotonic()
        self.restart_at = None
        log.info("started %s (pid %d)", self.name, self.process.pid)

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None


class Supervisor:
    """Start children in order, keep them running, stop them in reverse order."""

    def __init__(self, children: list[Child], grace: float = 15.0):
        self.children = children
        self.grace = grace
        self.stopping = False

    def start(self) -> None:
        """Start every child in order, waiting for each one's ``ready`` check."""
        try:
            for child in self.children:
                child.start()
                if child.ready is not None:
                    child.ready()
        except BaseException:
            self.stop()
            raise

    def poll(self) -> None:
        """One supervision step: notice exits, restart children whose back-off has passed."""
        now = time.monotonic()
        for child in self.children:
            if child.process is None:
                continue
            code = child.process.poll()
            if child.finished or (code == 0 and child.one_shot):
                if not child.finished:
                    log.info("%s finished", child.name)
                    child.finished = True
                continue
            if code is not None and child.restart_at is None and not self.stopping:
                child.history.append(code)
                if now - child.started_at > STABLE_AFTER:
                    child.backoff = BACKOFF_START
                child.restart_at = now + child.backoff
                log.warning("%s exited with %d; restarting in %.1fs", child.name, code, child.backoff)
                child.backoff = min(child.backoff * 2, BACKOFF_MAX)
            if child.restart_at is not None and now >= child.restart_at and not self.stopping:
                child.restarts += 1
                child.start()

    def run(self, until=lambda: False, interval: float = 0.2) -> None:
        """Supervise until SIGINT/SIGTERM (or ``until()`` is true), then stop everything."""
        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def request_stop(signum, _frame):
            log.info("received %s, stopping", signal.Signals(signum).name)
            self.stopping = True

        for s in previous:
            signal.signal(s, request_stop)
        try:
            while not self.stopping and not until():
                self.poll()
                time.sleep(interval)
        finally:
            self.stop()
            for s, handler in previous.items():
                signal.signal(s, handler)

    def stop(self) -> None:
        """SIGTERM each child (reverse order), wait up to ``grace`` s, then SIGKILL."""
        self.stopping = True
        for child in reversed(self.children):
            process = child.process
            if process is None or process.poll() is not None:
                continue
            process.terminate()
            try:
                process.wait(self.grace)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in %.0fs; killing it", child.name, self.grace)
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
            log.info("stopped %s", child.name)
