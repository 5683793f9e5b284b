"""A per-item lease in Redis: one run of a job item at a time, across workers.

Celery delivers at least once: the message of an item whose worker died, or that simply ran
past ``visibility_timeout``, is delivered again, possibly while the first run is still going.
Results are recorded once either way (HSETNX), but two runs at once waste a worker each and, for
a pathological item, hold two. So a run first takes the item's lease: ``SET NX PX`` of a token
on ``graspdb:job:<id>:lease:<index>``, renewed by a thread every ``ttl / 3`` while the handler
runs and deleted (only by its holder) when it ends. A second delivery that finds the lease held
is put back on the queue for when the lease would have lapsed; a run whose process was killed
stops renewing, so its lease lapses within ``ttl`` and the next delivery takes over.
"""
from __future__ import annotations

import os
import socket
import threading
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


class ItemLease:
    """The lease of item ``index`` of job ``job_id``; use ``acquire`` then ``with lease:``.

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
        self._stop = threading.Event()
        self._renewer: threading.Thread | None = None
        self._renew = redis.register_script(_RENEW)
        self._release = redis.register_script(_RELEASE)

    def acquire(self) -> bool:
        """Take the lease; False when another run holds it."""
        return bool(self.redis.set(self.key, self.token, nx=True, px=self.ttl_ms))

    def remaining(self) -> float:
        """Seconds until the current holder's lease lapses without renewal (0 if none)."""
        return max(self.redis.pttl(self.key), 0) / 1000.0

    def _keep(self) -> None:
        while not self._stop.wait(self.ttl_ms / 3000.0):
            try:
                self._renew(keys=[self.key], args=[self.token, self.ttl_ms])
            except (RedisError, OSError):  # a Redis blip: the next renewal (or the lapse) settles it
                pass

    def __enter__(self) -> "ItemLease":
        self._renewer = threading.Thread(target=self._keep, name="graspdb-lease", daemon=True)
        self._renewer.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._renewer is not None:
            self._renewer.join()
        self._release(keys=[self.key], args=[self.token])
