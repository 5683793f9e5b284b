"""The Celery application: broker and reliability settings, worker start-up and housekeeping.

Reliability choices (issue 4; each one's reason: docs/methods/service.md § The Celery app):
late acknowledgement (``task_acks_late`` + ``task_reject_on_worker_lost``); one message per pool
process (``worker_prefetch_multiplier=1``); each kind's soft and hard time limits on every
message (``GRASPDB_ITEM_TIME_LIMIT[S]``, prefork pool); JSON only, task arguments
``(job_id, index)`` with the request in Redis (``workers.payloads``); no Celery results
(``task_ignore_result``: the job record is the result store). A housekeeping thread in each
worker's main process writes a heartbeat and, under a Redis lock, re-enqueues the items of
stalled jobs while the queue is empty, reconciles the queue depth and prunes expired jobs.
"""
from __future__ import annotations

import logging
import socket
import threading
import time
from urllib.parse import urlsplit

import redis as redis_lib
import redis.asyncio as redis_asyncio
from celery import Celery, signals

from graspdb.settings import Settings, get_settings
from models_store.errors import StoreError
from workers.broker import CAPTURE_SCHEMES, QUEUE, TRANSPORT, send_item
from workers.jobstore import JobStore
from workers.resources import load_resources

log = logging.getLogger("graspdb.worker")

DEFAULT_REDIS_URL = "redis://127.0.0.1:6379/0"
BUILD_QUEUE = "graspdb-build"  # store-build tasks (models_store.build.cluster_build), minutes each
WORKERS_KEY = "graspdb:workers"  # sorted set: worker node name -> last heartbeat (unix s)
HEARTBEAT_EVERY = 5.0
HEARTBEAT_TTL = 3 * HEARTBEAT_EVERY
SWEEP_LOCK = "graspdb:sweep-lock"


def redis_url(settings: Settings) -> str:
    """The configured Redis URL, or the conventional local default."""
    return settings.redis_url or DEFAULT_REDIS_URL


def make_celery(settings: Settings) -> Celery:
    """A Celery app configured from ``settings``."""
    url = redis_url(settings)
    app = Celery("graspdb", broker=url, include=["workers.tasks"])
    if urlsplit(url).scheme in CAPTURE_SCHEMES:  # kombu's Redis transport, able to hand a job script its messages
        app.conf.broker_transport = TRANSPORT
    app.conf.update(
        task_serializer="json",
        accept_content=["json"],
        result_serializer="json",
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        result_expires=settings.job_expiry,
        task_default_queue=QUEUE,
        broker_transport_options={"visibility_timeout": settings.visibility_timeout},
        broker_connection_retry_on_startup=True,
        broker_connection_max_retries=None,
        worker_cancel_long_running_tasks_on_connection_loss=True,
        # Publishing fails fast when Redis is down, so the API can answer 503 in about a second.
        task_publish_retry_policy={
            "max_retries": 2,
            "interval_start": 0.0,
            "interval_step": 0.3,
            "interval_max": 0.5,
        },
        broker_pool_limit=20,
        worker_hijack_root_logger=False,
    )
    return app


app = make_celery(get_settings())


# A dead Redis must not hang anyone.
REDIS_OPTIONS = dict(socket_connect_timeout=2, socket_timeout=10, health_check_interval=15, retry_on_timeout=False)


def redis_client(settings: Settings) -> redis_lib.Redis:
    """A sync Redis client with short timeouts."""
    return redis_lib.Redis.from_url(redis_url(settings), **REDIS_OPTIONS)


def async_redis_client(settings: Settings) -> redis_asyncio.Redis:
    """An asyncio Redis client with the same timeouts (the API's job-events subscription)."""
    return redis_asyncio.Redis.from_url(redis_url(settings), **REDIS_OPTIONS)


def live_workers(client: redis_lib.Redis, now: float | None = None) -> list[str]:
    """Node names of workers whose heartbeat is fresh (stale entries are pruned)."""
    now = time.time() if now is None else now
    pipe = client.pipeline(transaction=False)
    pipe.zremrangebyscore(WORKERS_KEY, "-inf", now - HEARTBEAT_TTL)
    pipe.zrangebyscore(WORKERS_KEY, now - HEARTBEAT_TTL, "+inf")
    return [name.decode() for name in pipe.execute()[1]]


def enqueue(celery: Celery, settings: Settings, job_id: str, kinds: list[str], indices,
            countdown: float | None = None) -> None:
    """Publish one task per item index (:func:`send_item`). A new job's messages are written by
    its job script instead (``workers.broker.task_messages``)."""
    for index in indices:
        send_item(celery, settings, job_id, kinds, index, countdown)


class Housekeeper(threading.Thread):
    """Heartbeat and stalled-job sweep, running in a worker's main process."""

    def __init__(self, settings: Settings, hostname: str):
        super().__init__(name="graspdb-housekeeper", daemon=True)
        self.settings = settings
        self.hostname = hostname
        self.stopping = threading.Event()

    def run(self) -> None:

        client = redis_client(self.settings)
        jobs = JobStore(client, self.settings.job_expiry)
        while True:
            try:
                client.zadd(WORKERS_KEY, {self.hostname: time.time()})
                if client.set(SWEEP_LOCK, self.hostname, nx=True, ex=int(2 * HEARTBEAT_EVERY)):
                    if client.llen(QUEUE) == 0:
                        for job_id, missing, kinds in jobs.stalled(time.time(), self.settings.requeue_after):
                            log.warning("job %s: no progress for %.0fs, re-enqueuing %d items",
                                        job_id, self.settings.requeue_after, len(missing))
                            enqueue(app, self.settings, job_id, kinds, missing)
                    jobs.reconcile_depth()
                    jobs.prune_index()
            except (redis_lib.RedisError, OSError) as exc:  # broker down: try again next beat
                log.warning("housekeeping skipped: %s", exc)
            if self.stopping.wait(HEARTBEAT_EVERY):
                try:  # a clean stop leaves the count at once
                    client.zrem(WORKERS_KEY, self.hostname)
                except (redis_lib.RedisError, OSError):
                    pass
                return


_housekeeper: Housekeeper | None = None


# Celery's per-task lines ("received", "succeeded in"), one pair per request, are formatted and
# written on a request's path; the job record has the same facts (created, started, finished).
PER_TASK_LOGGERS = ("celery.worker.strategy", "celery.app.trace")


@signals.after_setup_logger.connect
def _quiet_per_task_lines(**_) -> None:
    for name in PER_TASK_LOGGERS:
        logging.getLogger(name).setLevel(max(logging.WARNING, logging.getLogger().getEffectiveLevel()))


@signals.worker_init.connect
def _load_resources(**_) -> None:
    """Load and verify the store once, in the main process, before the pool forks.

    Without a usable store yet the worker still starts: it can build one
    (``graspdb store build --cluster``); a request it serves meanwhile is answered with the
    store's error (503), and the store is loaded on the first request after it is built.
    """

    try:
        load_resources(get_settings())
    except StoreError as exc:
        log.warning("no usable store yet (%s): serving store builds; requests wait for the store", exc)


@signals.worker_ready.connect
def _start_housekeeper(sender=None, **_) -> None:
    global _housekeeper
    hostname = getattr(sender, "hostname", None) or socket.gethostname()
    _housekeeper = Housekeeper(get_settings(), hostname)
    _housekeeper.start()


@signals.worker_shutdown.connect
def _stop_housekeeper(**_) -> None:
    if _housekeeper is not None:
        _housekeeper.stopping.set()
