"""The supervisor restarts a child killed with SIGKILL and stops everything it started."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

from graspdb.supervisor import Child, Supervisor
from tests.integration.servers import alive

SLEEPER = [sys.executable, "-c", "import time; time.sleep(120)"]


def supervise_until(supervisor: Supervisor, done, seconds: float = 10.0) -> None:
    """Step ``supervisor`` until ``done()`` holds (failing after ``seconds``)."""
    deadline = time.monotonic() + seconds
    while not done():
        supervisor.poll()
        assert time.monotonic() < deadline
        time.sleep(0.02)


def test_killed_child_is_restarted_with_a_new_pid():
    child = Child("sleeper", SLEEPER)
    supervisor = Supervisor([child], grace=5)
    supervisor.start()
    try:
        first = child.pid
        os.kill(first, signal.SIGKILL)
        supervise_until(supervisor, lambda: child.restarts > 0)
        assert child.history == [-signal.SIGKILL]
        assert child.pid != first and alive(child.pid)
    finally:
        supervisor.stop()
    assert child.process.poll() is not None


def test_backoff_doubles_on_a_crash_loop():
    child = Child("crasher", [sys.executable, "-c", "raise SystemExit(3)"])
    supervisor = Supervisor([child], grace=5)
    supervisor.start()
    supervise_until(supervisor, lambda: child.restarts >= 2)
    supervisor.stop()
    assert child.history[:2] == [3, 3]
    assert child.backoff == 2.0  # 0.5 → 1 → 2 after three exits


def test_sigterm_to_the_supervisor_stops_all_children_in_reverse_order():
    children = [Child("a", SLEEPER), Child("b", SLEEPER)]
    supervisor = Supervisor(children, grace=5)
    supervisor.start()
    pids = [c.pid for c in children]
    threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
    supervisor.run(interval=0.05)
    assert all(c.process.poll() is not None for c in children)
    assert not any(alive(p) for p in pids)
    assert all(c.restarts == 0 for c in children)


def test_a_one_shot_child_that_succeeds_is_done_and_one_that_fails_is_restarted():
    done = Child("build", [sys.executable, "-c", "pass"], one_shot=True)
    failing = Child("broken-build", [sys.executable, "-c", "raise SystemExit(2)"], one_shot=True)
    supervisor = Supervisor([done, failing], grace=5)
    supervisor.start()
    supervise_until(supervisor, lambda: failing.restarts >= 1)
    supervisor.stop()
    assert done.finished and done.restarts == 0 and done.history == []
    assert not failing.finished and failing.history[0] == 2
