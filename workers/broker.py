"""Celery's task messages, written by the job script instead of published on their own.

A new job's record and its items' task messages go to Redis in one step: the API builds each
message with Celery's and kombu's own code (:func:`task_messages`: ``send_task`` on a producer
whose channel hands its final ``LPUSH`` back instead of sending it) and the job script
(``workers.jobstore.JobStore.create``) pushes them after it has written the job. That saves
the publish's round trip (and, with ``appendfsync always``, its fsync) on the path of every
request, and a job is never written without its messages or the other way round.

The capture uses kombu's Redis transport hook for publish batches (kombu ≥ 5.7), so what reaches
the worker is byte for byte what ``send_task`` would have pushed; without that transport
:func:`task_messages` returns None and the caller publishes after writing the job
(docs/methods/service.md § Captured task messages).
"""
from __future__ import annotations

import threading
import uuid

from celery import Celery
from kombu.exceptions import OperationalError
from kombu.transport import redis as kombu_redis
from redis.exceptions import RedisError

from graspdb.settings import Settings

TRANSPORT = "workers.broker:Transport"
CAPTURE_SCHEMES = ("redis", "rediss")
#: The queue of the job items and the name of the one task that runs any item (workers.tasks).
QUEUE = "graspdb"
TASK_NAME = "graspdb.run_item"


class _Captured:
    """Stands in for kombu's publish batch: collects the commands a publish would send."""

    def __init__(self):
        self.commands: list[tuple[str, tuple]] = []

    def add(self, name: str, *args) -> None:
        self.commands.append((name, args))


class Channel(kombu_redis.Channel):
    """kombu's Redis channel; while ``capture`` is set, a publish's commands are collected
    into it instead of being sent."""

    capture: _Captured | None = None

    def _put(self, queue, message, **kwargs):
        if self.capture is not None:
            kwargs["_publish_batch"] = self.capture
        return super()._put(queue, message, **kwargs)


class Transport(kombu_redis.Transport):
    Channel = Channel


def send_item(celery: Celery, settings: Settings, job_id: str, kinds: list[str], index: int,
              countdown: float | None = None, producer=None) -> None:
    """Publish item ``index``'s task (by name: the API never imports the algorithms) with its
    kind's soft and hard time limits (``Settings.time_limits``)."""
    soft, hard = settings.time_limits(kinds[int(index)])
    celery.send_task(TASK_NAME, args=[job_id, int(index)], queue=QUEUE, soft_time_limit=soft,
                     time_limit=hard, countdown=countdown, producer=producer)


def task_messages(celery: Celery, settings: Settings, job_id: str, kinds: list[str],
                  indices) -> list[tuple[str, bytes]] | None:
    """The ``(list key, message)`` of each item's task (``workers.celery_app.enqueue``'s
    messages, time limits included), built but not sent; None when this broker cannot
    capture them (publish with ``enqueue`` then)."""
    with celery.producer_or_acquire() as producer:
        channel = producer.channel
        if not isinstance(channel, Channel):
            return None
        channel.capture = captured = _Captured()
        try:
            for index in indices:
                send_item(celery, settings, job_id, kinds, index, producer=producer)
        finally:
            channel.capture = None
    if any(name != "lpush" for name, _ in captured.commands):  # e.g. queue expiry: not ours to replay
        return None
    return [(key, payload.encode() if isinstance(payload, str) else payload)
            for _, (key, payload) in captured.commands]


class MessageStock:
    """For each kind, the next one-item job's id and task message, built ahead of its request.

    Building a message with Celery's ``send_task`` costs time on a request's path, where the
    request would wait for it (measured: docs/methods/service.md § Captured task messages). The API
    builds the next one after each request has been answered (:meth:`refill`, in a background
    thread) and a request takes it (:meth:`take`). A message names its job, so the request that
    takes one writes its job under that id; a request whose job gets another id (a replayed
    Idempotency-Key) builds its own, and a message not taken is simply never pushed.

    Parameters
    ----------
    celery : Celery
        The API's app (its producer pool builds the messages).
    settings : Settings
        Gives each kind's time limits, which the message carries.
    """

    def __init__(self, celery: Celery, settings: Settings):
        self.celery, self.settings = celery, settings
        self._ready: dict[str, tuple[str, list[tuple[str, bytes]]]] = {}
        self._lock = threading.Lock()

    def take(self, kind: str) -> tuple[str, list[tuple[str, bytes]] | None]:
        """``(job id, its messages)`` built ahead for ``kind``, or a new id and None (none ready)."""
        with self._lock:
            ready = self._ready.pop(kind, None)
        return ready if ready is not None else (uuid.uuid4().hex, None)

    def refill(self, kind: str) -> None:
        """Build the next one-item job's message for ``kind`` (nothing when the broker cannot
        hand messages over, or Redis is down: the next request builds or publishes its own)."""
        job_id = uuid.uuid4().hex
        try:
            messages = task_messages(self.celery, self.settings, job_id, [kind], [0])
        except (OperationalError, RedisError, OSError):
            return
        if messages is not None:
            with self._lock:
                self._ready[kind] = (job_id, messages)
