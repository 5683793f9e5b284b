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
from models_store.store import Store, manifest_version
from workers.broker import MessageStock
from workers.jobstore import JobStore

STORE_RETRY_SECONDS = 10.0


@dataclass
class StoreHolder:
    """The verified store, opened lazily; a failure is remembered and retried after 10 s.

    A store whose build is still running opens partially (its objects, exemplars and the stages
    done so far) and is reopened when the build moves on, so each kind is served as soon as the
    stage it reads is in (:meth:`require`).
    """

    settings: Settings
    _store: Store | None = None
    _manifest: tuple | None = None  # models_store.store.manifest_version at the last open or failure
    _error: str | None = None
    _failed_at: float = 0.0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def get(self) -> Store:
        """The store, complete or partial, or :class:`StoreError` saying why there is none (and how
        far its build is)."""
        with self._lock:
            if self._store is not None and self._store.complete:
                return self._store
            version = manifest_version(self.settings.store_path())  # read before opening
            rewritten = version != self._manifest
            if self._store is not None and not rewritten:
                return self._store
            if self._error is None or rewritten or time.time() - self._failed_at >= STORE_RETRY_SECONDS:
                try:
                    self._store = Store.open(self.settings.store_path(), verify=True, partial=True)
                    self._manifest, self._error = version, None
                    return self._store
                except StoreError as exc:
                    self._store, self._manifest, self._error, self._failed_at = None, version, str(exc), time.time()
            raise StoreError(self._error + self._building())

    def require(self, stage: str | None) -> Store:
        """The store if it holds ``stage`` (None: any store), else :class:`StoreError` (503) naming
        the stage and the build's progress."""
        store = self.get()
        if stage is not None and stage not in store.stages:
            raise StoreError(f"{store.path}: stage {stage!r} not built yet{self._building()}")
        return store

    def build_status(self) -> dict | None:
        """The progress of a build of the configured store, while no complete store is open."""
        if self._store is not None and self._store.complete:
            return None
        return unfinished(read_status(self.settings.store_path()))

    def _building(self) -> str:
        building = unfinished(read_status(self.settings.store_path()))
        return f"; the store is being built ({describe(building)})" if building else ""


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
    stages: dict[str, str | None]  # kind name -> the store stage it reads (api.kinds.Kind.stage)

    def kinds_served(self, store: Store) -> list[str]:
        """The kinds ``store`` can serve (all, once complete; a partial store, those whose stage is in)."""
        return [name for name, stage in self.stages.items() if store.complete or stage is None or stage in store.stages]


async def context(request: Request) -> Context:
    """FastAPI dependency: the app's :class:`Context`.

    ``async`` although it awaits nothing: FastAPI runs a plain ``def`` dependency in its thread
    pool, a hop to another thread and back on the path of every request.
    """
    return request.app.state.ctx
