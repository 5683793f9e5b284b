"""Job records in Redis: the one place API and workers agree on what a job is.

Keys (all expire ``job_expiry`` seconds after the job was created)::

    graspdb:job:<id>            hash: total, kinds (JSON), created_at, started_at, finished_at,
                                last_progress_at, enqueued (0/1), cancelled (0/1), digest
    graspdb:job:<id>:items      hash: index -> packed request (see payloads.pack)
    graspdb:job:<id>:results    hash: index -> result JSON ({"error": ...} for a failed item)
    graspdb:jobs                sorted set of job ids by creation time (listing, paging)
    graspdb:jobs:active         set of unfinished job ids (the re-enqueue sweep)
    graspdb:idem:<key>          "<job id> <body digest>" for Idempotency-Key
    graspdb:job:<id>:events     pub/sub channel: "done" when the last item is written

Results are written with HSETNX, so an item that is delivered twice (its worker died after
computing, before acknowledging) is reported once: the first write wins and progress is the
number of fields, never a counter that a re-delivery could bump twice.
"""
from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass, field

from redis import Redis

from workers.payloads import pack, unpack

JOBS_INDEX = "graspdb:jobs"
ACTIVE = "graspdb:jobs:active"


def job_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}"


def items_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}:items"


def results_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}:results"


def events_channel(job_id: str) -> str:
    return f"graspdb:job:{job_id}:events"


def idempotency_key(key: str) -> str:
    return f"graspdb:idem:{key}"


@dataclass
class JobRecord:
    """What ``GET /v1/jobs/{id}`` reports (results loaded separately)."""

    id: str
    total: int
    kinds: list[str]
    created_at: float
    done: int
    cancelled: bool
    enqueued: bool
    started_at: float | None = None
    finished_at: float | None = None
    last_progress_at: float | None = None
    results: list[dict | None] = field(default_factory=list)

    @property
    def state(self) -> str:
        """``queued`` → ``running`` → ``done``; ``cancelled`` once DELETEd before it finished."""
        if self.done >= self.total:
            return "done"
        if self.cancelled:
            return "cancelled"
        if self.started_at is not None or self.done > 0:
            return "running"
        return "queued"


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different body."""


def _float(value: bytes | None) -> float | None:
    return float(value) if value not in (None, b"") else None


class JobStore:
    """Create, read, update and expire job records.

    Parameters
    ----------
    redis : redis.Redis
        A synchronous client (API and workers both use sync calls).
    expiry : int
        Seconds a job and everything it references lives.
    """

    def __init__(self, redis: Redis, expiry: int):
        self.redis = redis
        self.expiry = int(expiry)

    # -- creation ------------------------------------------------------------------------
    def reserve_idempotency(self, key: str, digest: str) -> tuple[str, bool]:
        """Claim ``key`` for a new job, or find the job it already names.

        Returns ``(job_id, new)``; raises :class:`IdempotencyConflict` when the key was used
        with another body. A key whose job has vanished (its creation failed) is reclaimed.
        """
        rkey = idempotency_key(key)
        job_id = uuid.uuid4().hex
        for _ in range(3):
            if self.redis.set(rkey, f"{job_id} {digest}", nx=True, ex=self.expiry):
                return job_id, True
            existing = self.redis.get(rkey)
            if existing is None:
                continue
            other_id, other_digest = existing.decode().split(" ", 1)
            if other_digest != digest:
                raise IdempotencyConflict(key)
            if self.redis.exists(job_key(other_id)):
                return other_id, False
            # The first request claimed the key and failed before writing its job.
            self.redis.delete(rkey)
        raise IdempotencyConflict(key)

    def create(self, job_id: str, kinds: list[str], requests: list, digest: str = "") -> None:
        """Write the job record and its packed item requests in one transaction."""
        now = time.time()
        pipe = self.redis.pipeline(transaction=True)
        array_keys: list[str] = []
        packed = {}
        for i, request in enumerate(requests):
            packed[i], keys = pack(self.redis, request, self.expiry, pipe=pipe)
            array_keys.extend(keys)
        pipe.hset(items_key(job_id), mapping=packed)
        pipe.hset(
            job_key(job_id),
            mapping={
                "total": len(kinds),
                "kinds": json.dumps(kinds),
                "created_at": now,
                "enqueued": 0,
                "cancelled": 0,
                "digest": digest,
            },
        )
        for key in (job_key(job_id), items_key(job_id), *array_keys):
            pipe.expire(key, self.expiry)
        pipe.zadd(JOBS_INDEX, {job_id: now})
        pipe.sadd(ACTIVE, job_id)
        pipe.execute()

    def mark_enqueued(self, job_id: str) -> None:
        self.redis.hset(job_key(job_id), mapping={"enqueued": 1, "last_progress_at": time.time()})

    # -- reading -------------------------------------------------------------------------
    def get(self, job_id: str, with_results: bool = False) -> JobRecord | None:
        """The job, or None when unknown or expired."""
        pipe = self.redis.pipeline(transaction=False)
        pipe.hgetall(job_key(job_id))
        pipe.hlen(results_key(job_id))
        if with_results:
            pipe.hgetall(results_key(job_id))
        out = pipe.execute()
        raw = out[0]
        if not raw:
            return None
        record = JobRecord(
            id=job_id,
            total=int(raw[b"total"]),
            kinds=json.loads(raw[b"kinds"]),
            created_at=float(raw[b"created_at"]),
            done=int(out[1]),
            cancelled=raw.get(b"cancelled") == b"1",
            enqueued=raw.get(b"enqueued") == b"1",
            started_at=_float(raw.get(b"started_at")),
            finished_at=_float(raw.get(b"finished_at")),
            last_progress_at=_float(raw.get(b"last_progress_at")),
        )
        if with_results:
            stored = {int(k): json.loads(v) for k, v in out[2].items()}
            record.results = [stored.get(i) for i in range(record.total)]
        return record

    def list(self, offset: int, limit: int) -> tuple[int, list[JobRecord]]:
        """Newest first; expired ids are pruned from the index on the way."""
        self.redis.zremrangebyscore(JOBS_INDEX, "-inf", time.time() - self.expiry)
        total = self.redis.zcard(JOBS_INDEX)
        ids = [i.decode() for i in self.redis.zrevrange(JOBS_INDEX, offset, offset + limit - 1)]
        records = [r for r in (self.get(i) for i in ids) if r is not None]
        return total, records

    def load_item(self, job_id: str, index: int):
        """The item's request with its arrays loaded, or None when the job expired."""
        text = self.redis.hget(items_key(job_id), index)
        return None if text is None else unpack(self.redis, text)

    def missing(self, job_id: str, total: int) -> list[int]:
        """Indices of items with no result yet."""
        have = {int(k) for k in self.redis.hkeys(results_key(job_id))}
        return [i for i in range(total) if i not in have]

    def has_result(self, job_id: str, index: int) -> bool:
        return bool(self.redis.hexists(results_key(job_id), index))

    # -- updates -------------------------------------------------------------------------
    def cancel(self, job_id: str) -> JobRecord | None:
        """Mark cancelled (items not yet run are skipped); None when the job is unknown."""
        if not self.redis.exists(job_key(job_id)):
            return None
        self.redis.hset(job_key(job_id), "cancelled", 1)
        self.redis.srem(ACTIVE, job_id)
        return self.get(job_id)

    def mark_started(self, job_id: str) -> None:
        self.redis.hsetnx(job_key(job_id), "started_at", time.time())

    def put_result(self, job_id: str, index: int, result_json: str) -> bool:
        """Record item ``index``'s result once; returns False when it was already recorded.

        The write that completes the job sets ``finished_at``, leaves the active set and
        publishes ``done`` to waiting requests.
        """
        now = time.time()
        pipe = self.redis.pipeline(transaction=True)
        pipe.hsetnx(results_key(job_id), index, result_json)
        pipe.expire(results_key(job_id), self.expiry)
        pipe.hlen(results_key(job_id))
        pipe.hget(job_key(job_id), "total")
        written, _, done, total = pipe.execute()
        if not written:
            return False
        self.redis.hset(job_key(job_id), "last_progress_at", now)
        if total is not None and done >= int(total):
            pipe = self.redis.pipeline(transaction=True)
            pipe.hsetnx(job_key(job_id), "finished_at", now)
            pipe.srem(ACTIVE, job_id)
            pipe.publish(events_channel(job_id), "done")
            pipe.execute()
        return True

    def stalled(self, now: float, after: float) -> list[tuple[str, list[int], list[str]]]:
        """Unfinished, uncancelled jobs with no progress for ``after`` seconds.

        Returns ``(job_id, missing item indices, kinds)`` for each, and touches their
        ``last_progress_at`` so the next sweep waits again.
        """
        out = []
        for raw_id in self.redis.smembers(ACTIVE):
            job_id = raw_id.decode()
            record = self.get(job_id)
            if record is None or record.cancelled or record.done >= record.total:
                self.redis.srem(ACTIVE, job_id)
                continue
            last = record.last_progress_at or record.created_at
            if now - last < after:
                continue
            self.redis.hset(job_key(job_id), "last_progress_at", now)
            out.append((job_id, self.missing(job_id, record.total), record.kinds))
        return out
