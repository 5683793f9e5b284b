"""A store build's progress, in a file beside the store: what ``/readyz`` and the planning
endpoints report while the build runs, and what the build writes as it goes.

``<parent>/.<store name>.build.json``: ``{"state": "building" | "done" | "failed", "stage",
"done", "total", "error", "pid", "updated"}`` (``updated``: seconds since the epoch). A build
whose process is gone without writing ``done`` or ``failed`` reads as ``stopped``.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from models_store.store import write_json_atomic


def status_path(store: Path) -> Path:
    """Where the build of ``store`` writes its progress."""
    store = Path(store)
    return store.parent / f".{store.name}.build.json"


def write_status(store: Path, state: str, stage: str, done: int, total: int, error: str | None = None) -> None:
    """Record the build's ``state`` and how far its ``stage`` is (``done`` of ``total`` units)."""
    path = status_path(store)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {"state": state, "stage": stage, "done": int(done), "total": int(total), "error": error,
                             "pid": os.getpid(), "updated": time.time()})


def read_status(store: Path) -> dict | None:
    """The last recorded progress of a build of ``store`` (None: none ever ran here)."""
    try:
        status = json.loads(status_path(store).read_text())
    except (OSError, ValueError):
        return None
    if status.get("state") == "building" and not _alive(int(status.get("pid", 0))):
        status["state"] = "stopped"
    return status


def describe(status: dict) -> str:
    """One line for a person: ``"building: stage forests, 1 of 2"``."""
    line = f"{status['state']}: stage {status['stage']}, {status['done']} of {status['total']}"
    return line + (f" ({status['error']})" if status.get("error") else "")


def _alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
