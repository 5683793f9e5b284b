"""Waking the requests that wait for their job: one Redis subscription per API process.

A request answered inline waits for its job's completion (or ``cancelled``) message on the
job's events channel (:func:`workers.jobstore.events_channel`); a one-item job's completion
message is its result, so the request answers from it without reading the job again. Subscribing per request costs a
fresh Redis connection each time (redis-py disconnects a closed pub/sub connection), with its
handshake, on the path of every request; instead one thread per process holds one pattern
subscription to every job's channel and sets the events of the requests waiting on that job.

A waiter still re-reads its job at least once a second, so a message lost while the
subscription reconnects (Redis restarted) delays an answer by at most that second; until the
subscription is up the requests re-read every 50 ms.
"""
from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from typing import Iterator

from redis import Redis
from redis.exceptions import RedisError

from workers.jobstore import events_channel

log = logging.getLogger("graspdb.api")

PATTERN = events_channel("*")
_PREFIX, _SUFFIX = PATTERN.split("*")
RECONNECT_AFTER = 1.0
SUBSCRIBE_WAIT = 0.5


class Watch:
    """One waiting request: ``event`` is set when its job publishes, ``message`` is what it
    published last (``done``, ``cancelled``, or a one-item job's result JSON)."""

    __slots__ = ("event", "message")

    def __init__(self):
        self.event = threading.Event()
        self.message: bytes | None = None


class CompletionWaiter:
    """Per-process registry of the requests waiting on jobs, fed by one pattern subscription.

    Parameters
    ----------
    redis : Redis
        The app's client (its connection pool lends the subscription its connection).
    """

    def __init__(self, redis: Redis):
        self.redis = redis
        self._waiting: dict[str, set[Watch]] = {}
        self._lock = threading.Lock()
        self._subscribed = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def subscribed(self) -> bool:
        return self._subscribed.is_set()

    def _start(self) -> None:
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._listen, name="graspdb-job-events", daemon=True)
                self._thread.start()

    def _listen(self) -> None:
        while not self._stopping.is_set():
            pubsub = self.redis.pubsub(ignore_subscribe_messages=True)
            try:
                pubsub.psubscribe(PATTERN)
                pubsub.get_message(timeout=1.0)  # the subscription's confirmation
                self._subscribed.set()
                while not self._stopping.is_set():
                    message = pubsub.get_message(timeout=1.0)
                    if message is not None and message["type"] == "pmessage":
                        self._wake(message["channel"].decode()[len(_PREFIX):-len(_SUFFIX) or None], message["data"])
            except (RedisError, OSError) as exc:
                log.warning("job events subscription lost (%s); waiting requests poll until it is back", exc)
            finally:
                self._subscribed.clear()
                pubsub.close()
            self._stopping.wait(RECONNECT_AFTER)

    def _wake(self, job_id: str, data: bytes) -> None:
        with self._lock:
            for watch in self._waiting.get(job_id, ()):
                watch.message = data
                watch.event.set()

    @contextmanager
    def watching(self, job_id: str) -> Iterator["Watch"]:
        """A :class:`Watch` woken when ``job_id`` publishes, registered for the block's duration."""
        self._start()
        self._subscribed.wait(SUBSCRIBE_WAIT)  # the process's first request: until the subscription is up
        watch = Watch()
        with self._lock:
            self._waiting.setdefault(job_id, set()).add(watch)
        try:
            yield watch
        finally:
            with self._lock:
                waiting = self._waiting.get(job_id)
                if waiting is not None:
                    waiting.discard(watch)
                    if not waiting:
                        del self._waiting[job_id]

    def recheck_after(self) -> float:
        """Seconds a waiter sleeps at most before re-reading its job."""
        return 1.0 if self.subscribed else 0.05

    def close(self) -> None:
        self._stopping.set()
