"""Per-app shared state: settings, the Redis client, job records, the Celery producer, the store,
the job-completion waiter, the task messages built ahead.

Created once by ``create_app`` and reached from a route with ``Depends(context)``. Nothing here
connects at creation: Redis is dialled on first use and the store is opened (and verified) on
first use, so an app starts even while Redis or the store is not there yet, and ``/readyz``
says which is missing.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from celery import Celery
from fastapi import Request
from redis import Redis

from api.waiter import CompletionWaiter
from graspdb.settings import Settings
from models_store.build_status import describe, read_status
from models_store.errors import StoreError
from models_store.store import Store
from workers.broker import MessageStock
from workers.jobstore import JobStore

STORE_RETRY_SECONDS = 10.0


@dataclass
class StoreHolder:
    """The verified store, opened lazily; a failure is remembered and retried after 10 s."""

    settings: Settings
    _store: Store | None = None
    _error: str | None = None
    _failed_at: float = 0.0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def get(self) -> Store:
        """The store, or :class:`StoreError` saying why there is none (and how far its build is)."""
        with self._lock:
            if self._store is not None:
                return self._store
            status = read_status(self.settings.store_path())
            built_since = status is not None and status["state"] == "done" and status["updated"] > self._failed_at
            if self._error is None or time.time() - self._failed_at >= STORE_RETRY_SECONDS or built_since:
                try:
                    self._store = Store.open(self.settings.store_path(), verify=True)
                    self._error = None
                    return self._store
                except StoreError as exc:
                    self._error, self._failed_at = str(exc), time.time()
            building = unfinished(status)
            raise StoreError(self._error + (f"; the store is being built ({describe(building)})" if building else ""))

    def build_status(self) -> dict | None:
        """The progress of a build of the configured store, while no usable store is open."""
        return None if self._store is not None else unfinished(read_status(self.settings.store_path()))


def unfinished(status: dict | None) -> dict | None:
    """``status`` while its build has not finished (None: no build, or a finished one)."""
    return status if status is not None and status["state"] != "done" else None


@dataclass
class Context:
    settings: Settings
    redis: Redis
    jobs: JobStore
    celery: Celery
    store: StoreHolder
    waiter: CompletionWaiter
    stock: MessageStock


async def context(request: Request) -> Context:
    """FastAPI dependency: the app's :class:`Context`.

    ``async`` although it awaits nothing: FastAPI runs a plain ``def`` dependency in its thread
    pool, a hop to another thread and back on the path of every request.
    """
    return request.app.state.ctx
