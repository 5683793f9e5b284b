"""Job records in Redis: the one place API and workers agree on what a job is.

Keys, all expiring ``job_expiry`` seconds after creation (the full table:
docs/methods/service.md § Job records): ``graspdb:job:<id>`` (the record), ``…:items`` (packed
requests), ``…:results``, ``…:events`` (pub/sub), ``graspdb:jobs`` and ``graspdb:jobs:active``
(listing, re-enqueue sweep), ``graspdb:idem:<key>`` (Idempotency-Key) and
``graspdb:queue:items`` (the queue depth admission control bounds, ``max_queued_items``).

Results are written once (HSETNX; progress is the number of fields), and the last item's write
finishes the job in the same Lua script; a job is admitted whole or refused with nothing written;
the depth is exact while jobs finish or are cancelled and :meth:`JobStore.reconcile_depth`
recomputes it for jobs that expired unfinished.
"""
from __future__ import annotations

import json
import time
import uuid
from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

from redis import Redis

from workers.item_lease import ItemLease
from workers.payloads import pack_doc, unpack_loaded

JOBS_INDEX = "graspdb:jobs"
ACTIVE = "graspdb:jobs:active"
QUEUE_DEPTH = "graspdb:queue:items"


def job_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}"


def items_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}:items"


def results_key(job_id: str) -> str:
    return f"graspdb:job:{job_id}:results"


def events_channel(job_id: str) -> str:
    return f"graspdb:job:{job_id}:events"


def failure_json(error: dict) -> str:
    """A failed item's stored result: ``{"error": error}``, the one way failures are written."""
    return json.dumps({"error": error})


def is_error_result(raw: bytes) -> bool:
    """Whether a stored result JSON is a failed item's (:func:`failure_json`), told from its first
    bytes so that an answer is not parsed to find out."""
    return raw.startswith(b'{"error": ')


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
    started_at: float | None = None
    finished_at: float | None = None
    last_progress_at: float | None = None
    results: list[dict | None] = field(default_factory=list)
    raw_results: list[bytes | None] = field(default_factory=list)  # the stored JSON, as written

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


class StartedItem(NamedTuple):
    """What :meth:`JobStore.start_item` read (and took).

    Attributes
    ----------
    record : JobRecord or None
        As :meth:`JobStore.get` (None: unknown or expired; nothing was written then).
    has_result : bool
        The item's result is already recorded (a re-delivery).
    request : bytes or None
        The item's packed request (:func:`workers.payloads.unpack_loaded` with ``arrays``
        loads its arrays).
    leased : bool
        The lease passed in is now held by its caller.
    lease_remaining : float
        Seconds until another holder's lease lapses, when it was held elsewhere (else 0).
    arrays : dict of str to bytes or None
        With the lease taken: array key → ``.npy`` bytes (None if expired) of every array the
        request references (:func:`workers.payloads.unpack_loaded`); else empty.
    """

    record: JobRecord | None
    has_result: bool
    request: bytes | None
    leased: bool
    lease_remaining: float
    arrays: dict[str, bytes | None]


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different body."""


class QueueFull(Exception):
    """Admitting the job would take the queue past ``max_queued_items``; nothing was written."""

    def __init__(self, items: int, depth: int, limit: int):
        super().__init__(f"{items} item(s) would take the queue past its limit: {depth} of {limit} queued")
        self.items, self.depth, self.limit = items, depth, limit


# KEYS: queue depth, job hash, items hash, jobs index, active set, then each array key the
# items reference, then the list key of each task message; ARGV: if_absent (0/1), max queued
# (-1: no limit), n items, expiry, now, id, kinds JSON, digest, m messages, the n packed
# requests, the n requests' array-key lists (JSON), then per array key its .npy bytes, or '' for
# a pre-existing one (an upload: its life is extended), then the m messages.
# Returns {1, depth} when written, {0, depth} when the job exists (if_absent), {-1, depth} when
# the queue is too full; nothing is written (or pushed) in the last two cases.
_CREATE = """
if ARGV[1] == '1' and redis.call('EXISTS', KEYS[2]) == 1 then return {0, 0} end
local n = tonumber(ARGV[3])
local m = tonumber(ARGV[9])
local depth = tonumber(redis.call('GET', KEYS[1]) or '0')
local limit = tonumber(ARGV[2])
if limit >= 0 and depth + n > limit then return {-1, depth} end
local expiry = ARGV[4]
for i = 1, n do
  redis.call('HSET', KEYS[3], i - 1, ARGV[9 + i], (i - 1) .. ':arrays', ARGV[9 + n + i])
end
redis.call('HSET', KEYS[2], 'total', n, 'kinds', ARGV[7], 'created_at', ARGV[5], 'cancelled', 0, 'digest', ARGV[8])
redis.call('EXPIRE', KEYS[2], expiry)
redis.call('EXPIRE', KEYS[3], expiry)
local arrays = #KEYS - m
for j = 6, arrays do
  local blob = ARGV[9 + 2 * n + j - 5]
  if blob == '' then redis.call('EXPIRE', KEYS[j], expiry) else redis.call('SET', KEYS[j], blob, 'EX', expiry) end
end
redis.call('ZADD', KEYS[4], ARGV[5], ARGV[6])
redis.call('SADD', KEYS[5], ARGV[6])
redis.call('INCRBY', KEYS[1], n)
for k = 1, m do
  redis.call('LPUSH', KEYS[arrays + k], ARGV[#ARGV - m + k])
end
return {1, depth}
"""

# KEYS[1] the job hash; ARGV: command and its arguments.
_IF_EXISTS = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
redis.call(ARGV[1], KEYS[1], unpack(ARGV, 2))
return 1
"""

# KEYS: results hash, job hash, active set, events channel, queue depth[, the run's lease];
# ARGV: index, result, expiry, now, id[, lease token]. The run is over either way: its lease
# goes first. The message that finishes a one-item job is its result itself, so a request
# waiting for it (api.kinds.wait_for_item) needs no further read.
_PUT_RESULT = """
if KEYS[6] and redis.call('GET', KEYS[6]) == ARGV[6] then redis.call('DEL', KEYS[6]) end
if redis.call('EXISTS', KEYS[2]) == 0 then return 0 end
if redis.call('HSETNX', KEYS[1], ARGV[1], ARGV[2]) == 0 then return 0 end
if redis.call('HGET', KEYS[2], 'cancelled') ~= '1' and tonumber(redis.call('GET', KEYS[5]) or '0') > 0 then
  redis.call('DECR', KEYS[5])
end
redis.call('EXPIRE', KEYS[1], ARGV[3])
redis.call('HSET', KEYS[2], 'last_progress_at', ARGV[4])
local total = tonumber(redis.call('HGET', KEYS[2], 'total'))
if total ~= nil and redis.call('HLEN', KEYS[1]) >= total then
  redis.call('HSETNX', KEYS[2], 'finished_at', ARGV[4])
  redis.call('SREM', KEYS[3], ARGV[5])
  redis.call('PUBLISH', KEYS[4], total == 1 and ARGV[2] or 'done')
end
return 1
"""


# KEYS: job hash, results hash, active set, events channel, queue depth; ARGV: id.
# Returns 0 for an unknown job, 1 once cancelled (a second cancel changes nothing).
_CANCEL = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
if redis.call('HGET', KEYS[1], 'cancelled') == '1' then return 1 end
redis.call('HSET', KEYS[1], 'cancelled', 1)
local open = tonumber(redis.call('HGET', KEYS[1], 'total')) - redis.call('HLEN', KEYS[2])
if open > 0 then
  local depth = tonumber(redis.call('GET', KEYS[5]) or '0')
  redis.call('SET', KEYS[5], math.max(depth - open, 0))
end
redis.call('SREM', KEYS[3], ARGV[1])
redis.call('PUBLISH', KEYS[4], 'cancelled')
return 1
"""

# KEYS: active set, queue depth. The depth from scratch: unfinished items of the active jobs
# that still exist and are not cancelled (job keys are derived here, so Redis Cluster is out;
# the service runs one Redis).
_RECONCILE = """
local depth = 0
for _, id in ipairs(redis.call('SMEMBERS', KEYS[1])) do
  local job = 'graspdb:job:' .. id
  local total = redis.call('HGET', job, 'total')
  if total and redis.call('HGET', job, 'cancelled') ~= '1' then
    depth = depth + math.max(tonumber(total) - redis.call('HLEN', job .. ':results'), 0)
  end
end
redis.call('SET', KEYS[2], depth)
return depth
"""


# KEYS: job hash, results hash, items hash[, lease]; ARGV: index, now[, lease token, lease ttl ms].
# Stamps started_at if the job exists and has none (HSETNX: no change, nothing reaches the AOF),
# then reads what a worker needs and, given a lease, takes it when the item is to run (the job
# exists, is not cancelled, has the item and no result for it): checking the result and taking
# the lease in one step leaves no gap in which another run could finish unseen. A run that took
# the lease gets the item's arrays too (their keys are derived here, as in _RECONCILE).
_START_ITEM = """
local job = redis.call('HGETALL', KEYS[1])
if #job == 0 then return {job, 0, 0, false, 0, 0, {}, {}} end
redis.call('HSETNX', KEYS[1], 'started_at', ARGV[2])
job = redis.call('HGETALL', KEYS[1])
local has_result = redis.call('HEXISTS', KEYS[2], ARGV[1])
local request = redis.call('HGET', KEYS[3], ARGV[1])
local leased, lease_ms, names, blobs = 0, 0, {}, {}
if KEYS[4] and has_result == 0 and request and redis.call('HGET', KEYS[1], 'cancelled') ~= '1' then
  if redis.call('SET', KEYS[4], ARGV[3], 'NX', 'PX', ARGV[4]) then leased = 1 else lease_ms = redis.call('PTTL', KEYS[4]) end
end
if leased == 1 then
  names = cjson.decode(redis.call('HGET', KEYS[3], ARGV[1] .. ':arrays') or '[]')
  if #names > 0 then blobs = redis.call('MGET', unpack(names)) end
end
return {job, redis.call('HLEN', KEYS[2]), has_result, request, leased, lease_ms, names, blobs}
"""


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
        self._if_exists = redis.register_script(_IF_EXISTS)
        self._put_result = redis.register_script(_PUT_RESULT)
        self._cancel = redis.register_script(_CANCEL)
        self._reconcile = redis.register_script(_RECONCILE)
        self._start_item = redis.register_script(_START_ITEM)
        self._create = redis.register_script(_CREATE)

    # -- creation ------------------------------------------------------------------------
    def reserve_idempotency(self, key: str, digest: str, job_id: str | None = None) -> tuple[str, bool]:
        """The job id ``key`` names: claimed now for a new job (``job_id``, or a new id), or the
        one it already names.

        Returns ``(job_id, new)``; raises :class:`IdempotencyConflict` when the key was used
        with another body. The job itself may not exist yet (the first request is still writing
        it, or died before it did): the caller creates it with :meth:`create` ``if_absent``, so
        concurrent requests with one key and one body end up with one job.
        """
        rkey = idempotency_key(key)
        job_id = job_id or uuid.uuid4().hex
        while True:
            if self.redis.set(rkey, f"{job_id} {digest}", nx=True, ex=self.expiry):
                return job_id, True
            existing = self.redis.get(rkey)
            if existing is None:  # expired between SET NX and GET: claim it again
                continue
            other_id, other_digest = existing.decode().split(" ", 1)
            if other_digest != digest:
                raise IdempotencyConflict(key)
            return other_id, False

    def create(self, job_id: str, kinds: list[str], requests: list, digest: str = "",
               if_absent: bool = False, max_queued: int | None = None,
               messages: Sequence[tuple[str, bytes]] = ()) -> bool:
        """Write the job record and its packed item requests in one atomic script, adding its
        items to the queue depth, then push ``messages`` (``(list key, task message)``, from
        ``workers.broker.task_messages``) onto their lists.

        With ``if_absent`` nothing is written when the job exists already, and the return value
        says whether this call created it. With ``max_queued``, :class:`QueueFull` is raised
        (nothing written) when the depth plus this job's items would pass it. Both checks, the
        writes and the pushes are one Lua script, so they hold at the moment of writing and a
        worker can never see a message before its job; it is one round trip (a WATCH/MULTI
        transaction and a separate publish took five).
        """
        packed = [pack_doc(request) for request in requests]
        blobs = {key: p.new_arrays.get(key, b"") for p in packed for key in p.keys}
        keys = [QUEUE_DEPTH, job_key(job_id), items_key(job_id), JOBS_INDEX, ACTIVE, *blobs,
                *(key for key, _ in messages)]
        args = [int(if_absent), -1 if max_queued is None else max_queued, len(kinds), self.expiry, time.time(),
                job_id, json.dumps(kinds), digest, len(messages), *(p.text for p in packed),
                *(json.dumps(p.keys) for p in packed), *blobs.values(), *(body for _, body in messages)]
        status, depth = self._create(keys=keys, args=args)
        if status < 0:
            raise QueueFull(len(kinds), int(depth), int(max_queued))
        return bool(status)

    def _update(self, key: str, command: str, *args) -> bool:
        """Run ``command key *args`` only if the job hash ``key`` exists (never resurrect it)."""
        return bool(self._if_exists(keys=[key], args=[command, *args]))

    # -- reading -------------------------------------------------------------------------
    def get(self, job_id: str, with_results: bool = False) -> JobRecord | None:
        """The job, or None when unknown or expired."""
        pipe = self.redis.pipeline(transaction=False)
        pipe.hgetall(job_key(job_id))
        pipe.hlen(results_key(job_id))
        if with_results:
            pipe.hgetall(results_key(job_id))
        return self._record(job_id, pipe.execute())

    def start_item(self, job_id: str, index: int, lease: ItemLease | None = None) -> StartedItem:
        """What a worker reads before running item ``index``, in one round trip (one write).

        Stamps the job's ``started_at`` unless it has one (a no-op write, so nothing reaches
        the AOF, for every item but the job's first). With ``lease``, takes it when the item is
        to run: the job exists and is not cancelled, the item has a request and no result.
        """
        keys = [job_key(job_id), results_key(job_id), items_key(job_id)]
        args: list = [index, time.time()]
        if lease is not None:
            keys.append(lease.key)
            args += [lease.token, lease.ttl_ms]
        job, n_results, has_result, request, leased, lease_ms, names, blobs = self._start_item(keys=keys, args=args)
        raw = dict(zip(job[0::2], job[1::2]))
        arrays = {name.decode() if isinstance(name, bytes) else name: blob or None for name, blob in zip(names, blobs)}
        return StartedItem(self._record(job_id, [raw, n_results]), bool(has_result), request, bool(leased),
                           max(int(lease_ms), 0) / 1000.0, arrays)

    def _record(self, job_id: str, out: list) -> JobRecord | None:
        """A :class:`JobRecord` from the replies to HGETALL job, HLEN results [, HGETALL results]."""
        raw = out[0]
        if b"total" not in raw:  # unknown, expired (or a stray partial hash)
            return None
        record = JobRecord(
            id=job_id,
            total=int(raw[b"total"]),
            kinds=json.loads(raw[b"kinds"]),
            created_at=float(raw[b"created_at"]),
            done=int(out[1]),
            cancelled=raw.get(b"cancelled") == b"1",
            started_at=_float(raw.get(b"started_at")),
            finished_at=_float(raw.get(b"finished_at")),
            last_progress_at=_float(raw.get(b"last_progress_at")),
        )
        if len(out) > 2:
            stored = {int(k): v for k, v in out[2].items()}
            record.raw_results = [stored.get(i) for i in range(record.total)]
            record.results = [None if v is None else json.loads(v) for v in record.raw_results]
        return record

    def list(self, offset: int, limit: int) -> tuple[int, list[JobRecord]]:
        """Newest first; expired ids are pruned from the index on the way."""
        self.prune_index()
        total = self.redis.zcard(JOBS_INDEX)
        ids = [i.decode() for i in self.redis.zrevrange(JOBS_INDEX, offset, offset + limit - 1)]
        records = [r for r in (self.get(i) for i in ids) if r is not None]
        return total, records

    def prune_index(self) -> int:
        """Drop expired jobs' ids from the listing index (the housekeeping does it too, so the
        index does not grow for ever when nobody lists jobs); returns how many."""
        return int(self.redis.zremrangebyscore(JOBS_INDEX, "-inf", time.time() - self.expiry))

    def load_item(self, job_id: str, index: int):
        """The item's request with its arrays loaded, or None when the job expired; the arrays
        are the ones its ``<index>:arrays`` list names, as the worker's start script reads them
        (:class:`InputError` for one that expired)."""
        text, names = self.redis.hmget(items_key(job_id), [index, f"{index}:arrays"])
        if text is None:
            return None
        keys = json.loads(names or "[]")
        return unpack_loaded(text, dict(zip(keys, self.redis.mget(keys))) if keys else {})

    def missing(self, job_id: str, total: int) -> list[int]:
        """Indices of items with no result yet."""
        have = {int(k) for k in self.redis.hkeys(results_key(job_id))}
        return [i for i in range(total) if i not in have]

    # -- updates -------------------------------------------------------------------------
    def cancel(self, job_id: str) -> JobRecord | None:
        """Mark cancelled (items not yet run are skipped, and leave the queue depth); None
        when the job is unknown. The ``cancelled`` message wakes requests waiting on it."""
        keys = [job_key(job_id), results_key(job_id), ACTIVE, events_channel(job_id), QUEUE_DEPTH]
        if not self._cancel(keys=keys, args=[job_id]):
            return None
        return self.get(job_id)

    def put_result(self, job_id: str, index: int, result_json: str, lease: ItemLease | None = None) -> bool:
        """Record item ``index``'s result once; returns False when it was already recorded
        (or the job has expired).

        The write that completes the job sets ``finished_at``, leaves the active set and
        publishes to waiting requests (``done``, or for a one-item job the result itself), in
        the same atomic script; given the run's ``lease``, the script releases it too.
        """
        keys = [results_key(job_id), job_key(job_id), ACTIVE, events_channel(job_id), QUEUE_DEPTH]
        args = [index, result_json, self.expiry, time.time(), job_id]
        if lease is not None:
            keys.append(lease.key)
            args.append(lease.token)
        written = bool(self._put_result(keys=keys, args=args))
        if lease is not None:
            lease.released_by_result()
        return written

    def depth(self) -> int:
        """Items accepted and not yet finished (of jobs not cancelled)."""
        return int(self.redis.get(QUEUE_DEPTH) or 0)

    def reconcile_depth(self) -> int:
        """Recompute the depth from the active jobs (atomically) and return it."""
        return int(self._reconcile(keys=[ACTIVE, QUEUE_DEPTH]))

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
