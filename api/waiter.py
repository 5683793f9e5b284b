"""Waking the requests that wait for their job: one Redis subscription per API process, read
by the event loop itself.

A request answered inline waits for its job's completion (or ``cancelled``) message on the
job's events channel (:func:`workers.jobstore.events_channel`); a one-item job's completion
message is its result. One task in the app's event loop holds one pattern subscription to
every job's channel and sets the events of the requests waiting on that job. A waiter still
re-reads its job at least once a second, so a message lost while the subscription reconnects
delays an answer by at most that second. Why not one subscription per request or a reader
thread: docs/methods/api.md "Waking waiting requests".
"""
from __future__ import annotations

import asyncio
import logging
from contextlib import contextmanager
from typing import Callable, Iterator

from redis.asyncio import Redis
from redis.exceptions import RedisError

from workers.jobstore import events_channel

log = logging.getLogger("graspdb.api")

PATTERN = events_channel("*")
_PREFIX, _SUFFIX = PATTERN.split("*")
RECONNECT_AFTER = 1.0
SUBSCRIBE_WAIT = 0.5


class Watch:
    """One waiting request: :meth:`wait` returns when its job publishes; ``message`` is what it
    published last (``done``, ``cancelled``, or a one-item job's result JSON)."""

    __slots__ = ("event", "message")

    def __init__(self):
        self.event = asyncio.Event()
        self.message: bytes | None = None

    async def wait(self, timeout: float) -> None:
        """Until the job publishes or ``timeout`` seconds pass (then the caller re-reads the job)."""
        try:
            await asyncio.wait_for(self.event.wait(), timeout)
        except asyncio.TimeoutError:
            pass
        self.event.clear()


class CompletionWaiter:
    """Per-process registry of the requests waiting on jobs, fed by one pattern subscription.

    Parameters
    ----------
    connect : callable returning a redis.asyncio.Redis
        Dials Redis for the subscription. The listening task starts on the first request, in the
        event loop that serves it, and dials its own client there (asyncio connections belong to
        one loop); it starts again in another loop if the app is served by a new one (tests).
    """

    def __init__(self, connect: Callable[[], Redis]):
        self.connect = connect
        self._waiting: dict[str, set[Watch]] = {}
        self._subscribed = asyncio.Event()
        self._task: asyncio.Task | None = None

    @property
    def subscribed(self) -> bool:
        return self._subscribed.is_set()

    def _start(self) -> None:
        loop = asyncio.get_running_loop()
        if self._task is None or self._task.done() or self._task.get_loop() is not loop:
            self._subscribed = asyncio.Event()
            self._task = loop.create_task(self._listen(), name="graspdb-job-events")

    async def _listen(self) -> None:
        while True:
            redis = self.connect()
            pubsub = redis.pubsub(ignore_subscribe_messages=True)
            try:
                await pubsub.psubscribe(PATTERN)
                self._subscribed.set()
                while True:
                    message = await pubsub.get_message(timeout=1.0)
                    if message is not None and message["type"] == "pmessage":
                        self._wake(message["channel"].decode()[len(_PREFIX):-len(_SUFFIX) or None], message["data"])
            except (RedisError, OSError) as exc:
                log.warning("job events subscription lost (%s); waiting requests poll until it is back", exc)
            finally:
                self._subscribed.clear()
                await _quietly_close(pubsub, redis)
            await asyncio.sleep(RECONNECT_AFTER)

    def _wake(self, job_id: str, data: bytes) -> None:
        for watch in self._waiting.get(job_id, ()):
            watch.message = data
            watch.event.set()

    async def until_subscribed(self) -> None:
        """The process's first request waits (at most ``SUBSCRIBE_WAIT``) until the subscription is up."""
        self._start()
        if not self._subscribed.is_set():
            try:
                await asyncio.wait_for(self._subscribed.wait(), SUBSCRIBE_WAIT)
            except asyncio.TimeoutError:
                pass

    @contextmanager
    def watching(self, job_id: str) -> Iterator[Watch]:
        """A :class:`Watch` woken when ``job_id`` publishes, registered for the block's duration
        (call :meth:`until_subscribed` first)."""
        watch = Watch()
        self._waiting.setdefault(job_id, set()).add(watch)
        try:
            yield watch
        finally:
            waiting = self._waiting.get(job_id)
            if waiting is not None:
                waiting.discard(watch)
                if not waiting:
                    del self._waiting[job_id]

    def recheck_after(self) -> float:
        """Seconds a waiter sleeps at most before re-reading its job."""
        return 1.0 if self.subscribed else 0.05

    def close(self) -> None:
        if self._task is not None and not self._task.done():
            self._task.cancel()


async def _quietly_close(pubsub, redis: Redis) -> None:
    """Close a subscription and its client; a connection Redis already dropped is closed anyway."""
    try:
        await pubsub.aclose()
        await redis.aclose()
    except (RedisError, OSError):
        pass
