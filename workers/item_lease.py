"""A per-item lease in Redis: one run of a job item at a time, across workers.

Celery delivers at least once: the message of an item whose worker died, or that simply ran
past ``visibility_timeout``, is delivered again, possibly while the first run is still going.
Results are recorded once either way (HSETNX), but two runs at once waste a worker each and, for
a pathological item, hold two. So a run first takes the item's lease: ``SET NX PX`` of a token
on ``graspdb:job:<id>:lease:<index>``, renewed every ``ttl / 3`` by the process's renewal thread
while the handler runs and deleted (only by its holder) when it ends. A second delivery that finds the lease held
is put back on the queue for when the lease would have lapsed; a run whose process was killed
stops renewing, so its lease lapses within ``ttl`` and the next delivery takes over.
"""
from __future__ import annotations

import os
import socket
import threading
import time
import uuid

from redis import Redis, RedisError

LEASE_SECONDS = 10.0

# KEYS[1] the lease; ARGV: token, ttl ms. Renew or release only while it is ours.
_RENEW = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('PEXPIRE', KEYS[1], ARGV[2]) end
return 0
"""
_RELEASE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


def lease_key(job_id: str, index: int) -> str:
    return f"graspdb:job:{job_id}:lease:{index}"


class _Renewer(threading.Thread):
    """The process's one renewal thread: renews every lease held in this process, each every
    ``ttl / 3``. One thread for all, started on the first lease: starting (and joining) a thread
    per item was measurable on the path of every request (docs/methods/service.md § Item leases)."""

    def __init__(self):
        super().__init__(name="graspdb-lease", daemon=True)
        self.held: dict[ItemLease, float] = {}  # lease -> monotonic time it is next due
        self.changed = threading.Condition()

    def add(self, lease: "ItemLease") -> None:
        with self.changed:
            self.held[lease] = time.monotonic() + lease.ttl_ms / 3000.0
            self.changed.notify()

    def discard(self, lease: "ItemLease") -> None:
        with self.changed:
            self.held.pop(lease, None)

    def run(self) -> None:
        while True:
            with self.changed:
                now = time.monotonic()
                due = [lease for lease, at in self.held.items() if at <= now]
                for lease in due:
                    self.held[lease] = now + lease.ttl_ms / 3000.0
                wait = min(self.held.values(), default=now + 1.0) - now
            for lease in due:
                try:
                    lease._renew(keys=[lease.key], args=[lease.token, lease.ttl_ms])
                except (RedisError, OSError):  # a Redis blip: the next renewal (or the lapse) settles it
                    pass
            with self.changed:
                self.changed.wait(max(wait, 0.0))


_renewer: _Renewer | None = None
_renewer_lock = threading.Lock()


def renewer() -> _Renewer:
    """This process's renewal thread (a forked pool process starts its own)."""
    global _renewer
    with _renewer_lock:
        if _renewer is None or not _renewer.is_alive():
            _renewer = _Renewer()
            _renewer.start()
        return _renewer


class ItemLease:
    """The lease of item ``index`` of job ``job_id``: taken by ``acquire`` (or by
    :meth:`workers.jobstore.JobStore.start_item`), then held with ``with lease:``.

    Leaving the block releases it, unless the run's result write already did
    (:meth:`workers.jobstore.JobStore.put_result` deletes the lease in the same script and calls
    :meth:`released_by_result`).

    Parameters
    ----------
    redis : redis.Redis
        Sync client (shared with the renewal thread: redis-py's pool is thread-safe).
    job_id, index : the item.
    ttl : float
        Seconds the lease outlives its last renewal (how long a dead holder blocks the item).
    """

    def __init__(self, redis: Redis, job_id: str, index: int, ttl: float = LEASE_SECONDS):
        self.redis, self.key, self.ttl_ms = redis, lease_key(job_id, index), int(ttl * 1000)
        self.token = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex}"
        self._released = False
        self._renew = redis.register_script(_RENEW)
        self._release = redis.register_script(_RELEASE)

    def acquire(self) -> bool:
        """Take the lease; False when another run holds it."""
        return bool(self.redis.set(self.key, self.token, nx=True, px=self.ttl_ms))

    def released_by_result(self) -> None:
        """The result write deleted the lease: leaving the block has nothing left to release."""
        self._released = True

    def __enter__(self) -> "ItemLease":
        renewer().add(self)
        return self

    def __exit__(self, *exc) -> None:
        renewer().discard(self)
        if not self._released:
            self._release(keys=[self.key], args=[self.token])
