"""A store build fanned out over the Celery workers: each object's work is one task.

``graspdb store build --cluster`` (:func:`cluster_runner`) publishes one
``graspdb.build_object`` task per object still to build and waits for the workers' reports; a
worker (:func:`build_object_task`) regenerates the object from the catalog, checks its
configuration hash against the build's, renders, labels and writes ``objects/<id>/`` into the
shared store directory. The model stages then run once, in the building process.

Reliability (late acknowledgement, atomic per-object writes, a per-object Redis lock) and the
simplification of regenerating the catalog per worker: docs/methods/store.md "Cluster build".
"""
from __future__ import annotations

import functools
import json
import os
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Callable, Iterable, Iterator

import redis as redis_lib
from redis.exceptions import LockError

from graspdb.embedded_redis import EmbeddedRedis, wait_ready
from graspdb.settings import Settings, get_settings
from graspdb.supervisor import Child, Supervisor
from models_store.build.pipeline import (
    BuildConfig,
    _mesh_bytes_sha,
    build_object,
    make_catalog,
    object_is_done,
    write_object,
)
from models_store.build.profiles import Profile
from models_store.errors import StoreError
from workers.celery_app import BUILD_QUEUE, app, live_workers, make_celery, redis_client
from workers.shared.gripper import Gripper

BUILD_TASK = "graspdb.build_object"
#: Seconds between checks for live workers while none has reported.
WAIT_NOTICE_EVERY = 30.0
TRANSIENT = (redis_lib.ConnectionError, redis_lib.TimeoutError)


def reports_key(build_id: str) -> str:
    """Redis list the workers push one JSON report per finished object onto."""
    return f"graspdb:build:{build_id}:reports"


def object_lock_key(root: str, object_id: str) -> str:
    return f"graspdb:build-lock:{root}:{object_id}"


@functools.lru_cache(maxsize=4)
def _catalog(profile_json: str, meshes: str | None) -> dict:
    """``{object_id: (index, CatalogObject)}`` of a build, generated once per worker process."""

    objects = make_catalog(Profile(**json.loads(profile_json)), Path(meshes) if meshes else None)
    return {o.object_id: (i, o) for i, o in enumerate(objects)}


def build_one(root: Path, spec: dict, object_id: str, config_hash: str, lock: Callable[[], object] | None = None) -> str:
    """Build and write object ``object_id`` of the build described by ``spec`` (the worker's side).

    Parameters
    ----------
    root : Path
        The store directory (shared by the building process and every worker).
    spec : dict
        ``{"profile": Profile.to_dict(), "gripper": Gripper.to_dict(), "meshes": str | None}``.
    object_id : str
    config_hash : str
        :meth:`BuildConfig.object_hash` the building process computed for this object.
    lock : callable, optional
        Context-manager factory held while the object is built and written.

    Returns
    -------
    str
        ``"built"`` or ``"done"`` (it already was).

    Raises
    ------
    StoreError
        The object is unknown to this worker's catalog, or its configuration differs.
    """

    objects = _catalog(json.dumps(spec["profile"], sort_keys=True), spec.get("meshes"))
    if object_id not in objects:
        raise StoreError(f"{object_id}: not in this worker's catalog (another code revision or mesh directory?)")
    index, obj = objects[object_id]
    config = BuildConfig.of(Profile(**spec["profile"]), Gripper.from_dict(spec["gripper"]))
    if config.object_hash(obj, _mesh_bytes_sha(obj)[1]) != config_hash:
        raise StoreError(f"{object_id}: this worker's build configuration differs from the build's "
                         "(another code revision, catalog or gripper?); not mixing it in")
    with (lock() if lock is not None else _no_lock()):
        if object_is_done(root, obj, config):
            return "done"
        write_object(root, obj, build_object(obj, index, config), config)
    return "built"


class _no_lock:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class ObjectLock:
    """A Redis lock on one object of a build, lapsing after ``timeout`` s (its holder may die).

    An object that takes longer than the lease is still written atomically, so a lapsed lock
    is not an error: it only means another worker may have built the object too.
    """

    def __init__(self, client: redis_lib.Redis, name: str, timeout: float):
        self.lock = client.lock(name, timeout=timeout, blocking_timeout=timeout)

    def __enter__(self) -> "ObjectLock":
        self.lock.acquire()
        return self

    def __exit__(self, *exc) -> bool:
        try:
            self.lock.release()
        except LockError:  # lapsed while the object was built (LockNotOwnedError is one)
            pass
        return False


@app.task(name=BUILD_TASK, bind=True, autoretry_for=TRANSIENT, retry_backoff=1, retry_backoff_max=30,
          max_retries=get_settings().task_max_retries)
def build_object_task(self, build_id: str, root: str, spec: dict, object_id: str, config_hash: str) -> None:
    """Celery task: :func:`build_one`, then one report on the build's list (an error is reported, not retried)."""
    settings = get_settings()
    client = redis_client(settings)
    lock = functools.partial(ObjectLock, client, object_lock_key(root, object_id), settings.visibility_timeout)
    try:
        report = {"object": object_id, "status": build_one(Path(root), spec, object_id, config_hash, lock)}
    except TRANSIENT:
        raise
    except Exception as exc:  # the object cannot be built here: the build stops with this message
        report = {"object": object_id, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
    pipe = client.pipeline()
    pipe.rpush(reports_key(build_id), json.dumps(report))
    pipe.expire(reports_key(build_id), settings.job_expiry)
    pipe.execute()


# -- the building process's side -----------------------------------------------------------------

def publish(celery, build_id: str, root: Path, spec: dict, jobs: list[tuple[str, str]]) -> None:
    """One build task per ``(object_id, config_hash)`` on the build queue."""
    for object_id, config_hash in jobs:
        celery.send_task(BUILD_TASK, args=[build_id, str(root), spec, object_id, config_hash], queue=BUILD_QUEUE)


def collect(client: redis_lib.Redis, build_id: str, expected: set[str], poll: Callable[[], None] = lambda: None,
            timeout: float = 1.0) -> Iterator[str]:
    """Yield each expected object id as a worker reports it finished; raise StoreError on a failed one.

    ``poll`` runs between waits (it keeps local workers alive and warns when none is live).
    """
    pending = set(expected)
    while pending:
        item = client.blpop([reports_key(build_id)], timeout=timeout)
        if item is None:
            poll()
            continue
        report = json.loads(item[1])
        if report["status"] == "error":
            raise StoreError(f"store build on the cluster: {report['object']}: {report['error']}")
        if report["object"] in pending:
            pending.discard(report["object"])
            yield report["object"]


class LocalWorkers:
    """``n`` ``graspdb worker`` processes on the Redis at ``url`` (None: an embedded one), supervised for the build."""

    def __init__(self, url: str | None, n_workers: int, store: Path, settings: Settings):

        self._tmp = None
        children = []
        if url is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="graspdb-build-redis-")
            redis = EmbeddedRedis(Path(self._tmp.name), fsync="everysec")
            url = redis.url
            children.append(Child("redis", redis.argv, None, ready=functools.partial(wait_ready, url)))
        env = {k: v for k, v in os.environ.items() if not k.startswith("GRASPDB_")}
        env.update(GRASPDB_REDIS_URL=url, GRASPDB_STORE=str(store),
                   GRASPDB_VISIBILITY_TIMEOUT=str(settings.visibility_timeout))
        children += [Child(f"build-worker-{i + 1}", [sys.executable, "-m", "graspdb", "worker", "--concurrency=1",
                                                     f"--hostname=build-{i + 1}-{os.getpid()}@%h", "--loglevel=WARNING"],
                           env) for i in range(n_workers)]
        self.url = url
        self.supervisor = Supervisor(children)

    def __enter__(self) -> "LocalWorkers":
        self.supervisor.start()
        return self

    def __exit__(self, *exc) -> None:
        self.supervisor.stop()
        if self._tmp is not None:
            self._tmp.cleanup()


def cluster_runner(*, redis_url: str | None, local_workers: int, meshes_dir: Path | None,
                   settings: Settings | None = None) -> Callable[[list], Iterable[str]]:
    """A ``run_objects`` for :func:`models_store.build.pipeline.build_store` that fans the objects out as tasks.

    Parameters
    ----------
    redis_url : str or None
        The cluster's Redis; None starts an embedded one (then ``local_workers`` must be ≥ 1).
    local_workers : int
        ``graspdb worker`` processes to start here (they join the cluster's own workers).
    meshes_dir : Path, optional
        The build's extra meshes (the same path must be readable on every worker).
    """
    settings = settings or get_settings()
    if redis_url is None and local_workers < 1:
        raise StoreError("--cluster without GRASPDB_REDIS_URL starts an embedded Redis: give it --workers N (N ≥ 1)")

    def run(todo: list) -> Iterator[str]:
        if not todo:
            return
        root, _, _, config = todo[0]

        spec = {"profile": config.profile.to_dict(), "gripper": config.gripper.to_dict(),
                "meshes": str(Path(meshes_dir).resolve()) if meshes_dir else None}
        jobs = [(obj.object_id, config.object_hash(obj, _mesh_bytes_sha(obj)[1])) for _, obj, _, _ in todo]
        build_id = uuid.uuid4().hex
        root = Path(root).resolve()
        if redis_url is not None and local_workers == 0:
            yield from _fan_out(redis_url, build_id, root, spec, jobs, settings, lambda: None)
            return
        with LocalWorkers(redis_url, local_workers, root, settings) as local:
            yield from _fan_out(local.url, build_id, root, spec, jobs, settings, local.supervisor.poll)

    return run


def _fan_out(url: str, build_id: str, root: Path, spec: dict, jobs: list[tuple[str, str]], settings: Settings,
             poll: Callable[[], None]) -> Iterator[str]:
    cluster_settings = settings.model_copy(update={"redis_url": url})
    celery = make_celery(cluster_settings)
    client = redis_client(cluster_settings)
    last_notice = [time.monotonic()]

    def watch() -> None:
        poll()
        if time.monotonic() - last_notice[0] > WAIT_NOTICE_EVERY:
            last_notice[0] = time.monotonic()
            if not live_workers(client):
                print(f"graspdb: no live worker on {url} yet; start `graspdb worker` where the store "
                      f"directory {root} is mounted", file=sys.stderr)

    try:
        publish(celery, build_id, root, spec, jobs)
        yield from collect(client, build_id, {object_id for object_id, _ in jobs}, watch)
    finally:
        client.delete(reports_key(build_id))
        client.close()
        celery.close()
