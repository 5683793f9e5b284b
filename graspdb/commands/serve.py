"""``graspdb serve`` (API + workers, one command on a fresh machine) and ``graspdb worker``.

``graspdb serve``:

1. opens the store (``GRASPDB_STORE`` or ``models_store/data/<profile>``) and, if there is
   none or it is unusable, builds it with a progress bar (``GRASPDB_PROFILE``, default small);
2. without ``GRASPDB_REDIS_URL``, starts an embedded Redis on loopback (``graspdb.embedded_redis``,
   AOF in ``GRASPDB_REDIS_DIR``);
3. starts ``--workers`` worker processes and the API (uvicorn), and supervises them
   (``graspdb.supervisor``): a process that dies is restarted; Ctrl-C stops everything it started.

``--workers 0`` runs the API alone (scale-out: workers run elsewhere with ``graspdb worker``).
"""
from __future__ import annotations

import argparse
import fcntl
import logging
import os
import sys

from graspdb.cli import CLIError
from graspdb.supervisor import Child, Supervisor


def register(subparsers: argparse._SubParsersAction) -> None:
    serve = subparsers.add_parser("serve", help="run the API and workers (embedded Redis if none configured)")
    serve.add_argument("--host", help="API bind address (default GRASPDB_HOST, 127.0.0.1)")
    serve.add_argument("--port", type=int, help="API port (default GRASPDB_PORT, 8000)")
    serve.add_argument("--workers", type=int, help="worker processes (default GRASPDB_WORKERS, 1); 0: API only")
    serve.add_argument("--concurrency", type=int, help="pool processes per worker (default GRASPDB_WORKER_CONCURRENCY)")
    serve.add_argument("--no-build", action="store_true", help="fail instead of building a missing store")
    serve.set_defaults(func=run_serve)

    worker = subparsers.add_parser("worker", help="run one Celery worker against GRASPDB_REDIS_URL")
    worker.add_argument("--concurrency", type=int, help="pool processes (default GRASPDB_WORKER_CONCURRENCY)")
    worker.add_argument("--pool", default="prefork", choices=["prefork", "solo", "threads"],
                        help="Celery pool (prefork: a crashed task process is replaced and its item re-run)")
    worker.add_argument("--hostname", help="Celery node name (default worker-<pid>@<host>)")
    worker.add_argument("--loglevel", default="INFO")
    worker.set_defaults(func=run_worker)


def run_worker(args: argparse.Namespace) -> int:
    from graspdb.settings import get_settings
    from workers.broker import QUEUE
    from workers.celery_app import BUILD_QUEUE, app

    settings = get_settings()
    concurrency = args.concurrency or settings.worker_concurrency
    # The store-build tasks sit above the workers' layer: the worker command adds them by name.
    app.conf.include = [*app.conf.include, "models_store.build.cluster_build"]
    app.worker_main([
        "worker",
        f"--loglevel={args.loglevel}",
        f"--concurrency={concurrency}",
        f"--pool={args.pool}",
        f"--hostname={args.hostname or f'worker-{os.getpid()}@%h'}",
        "--queues", f"{QUEUE},{BUILD_QUEUE}",
        # Mingle and gossip synchronise worker state we do not use; they cost seconds at start.
        "--without-mingle",
        "--without-gossip",
    ])
    return 0


def store_build(settings, build: bool, env: dict[str, str]) -> Child | None:
    """None when the configured store opens; else its build as a supervised one-shot child.

    The build runs beside the API and the workers (its progress bar on this terminal, its
    progress in ``/readyz``): the service answers at once, planning requests get 503 with
    ``Retry-After`` until the store is built, then are served without a restart. A build that
    dies is restarted and resumes where it stopped.
    """
    from models_store.errors import StoreError
    from models_store.store import Store

    path = settings.store_path()
    try:
        Store.open(path, verify=True)
        return None
    except StoreError as exc:
        if not build:
            raise CLIError(f"no usable store at {path}: {exc}") from None
        print(f"graspdb: no usable store at {path} ({exc}); building profile {settings.profile!r} while the "
              "API starts (GET /readyz for its progress)", file=sys.stderr)
    return Child("store-build", [sys.executable, "-m", "graspdb", "store", "build", "--profile", settings.profile,
                                 "--out", str(path), "--workers", str(min(2, os.cpu_count() or 1))], env, one_shot=True)


def claim(data_dir) -> object:
    """Lock the embedded Redis's data directory: two servers on one AOF would corrupt it."""
    lock = open(data_dir / "serve.lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise CLIError(f"another graspdb serve runs the embedded Redis in {data_dir}; "
                       "stop it, or set GRASPDB_REDIS_DIR (or GRASPDB_REDIS_URL)") from None
    return lock


def run_serve(args: argparse.Namespace) -> int:
    from graspdb.embedded_redis import EmbeddedRedis, wait_ready
    from graspdb.settings import get_settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = get_settings()
    host = args.host or settings.host
    port = args.port if args.port is not None else settings.port
    n_workers = settings.workers if args.workers is None else args.workers
    concurrency = args.concurrency or settings.worker_concurrency
    env = dict(os.environ, GRASPDB_STORE=str(settings.store_path()))
    build = store_build(settings, not args.no_build, env)
    children: list[Child] = []
    redis: EmbeddedRedis | None = None
    lock = None
    if settings.redis_url:
        url = settings.redis_url
    elif n_workers == 0:
        raise CLIError("--workers 0 (API only) needs GRASPDB_REDIS_URL: the workers must share its Redis")
    else:
        redis = EmbeddedRedis(settings.redis_dir, fsync=settings.redis_appendfsync)
        url = redis.url
        redis.data_dir.mkdir(parents=True, exist_ok=True)
        lock = claim(redis.data_dir)  # held (open) until serve returns
        children.append(Child("redis", redis.argv, env, ready=lambda: wait_ready(url)))
    env["GRASPDB_REDIS_URL"] = url
    if build is not None:
        children.append(build)
    python = sys.executable
    for i in range(n_workers):
        children.append(Child(
            f"worker-{i + 1}",
            [python, "-m", "graspdb", "worker", f"--concurrency={concurrency}", f"--hostname=worker-{i + 1}@%h"],
            env,
        ))
    children.append(Child(
        "api",
        [python, "-m", "uvicorn", "--factory", "api.app:create_app", "--host", host, "--port", str(port),
         "--timeout-graceful-shutdown", "10"],
        env,
    ))

    supervisor = Supervisor(children)
    supervisor.start()
    if redis is not None:
        print(f"graspdb: embedded Redis {url} (AOF in {redis.data_dir}, appendfsync {redis.fsync})", file=sys.stderr)
    print(f"graspdb: serving http://{host}:{port} (docs /docs) with {n_workers} worker(s); Ctrl-C stops",
          file=sys.stderr)
    supervisor.run()
    if lock is not None:
        lock.close()
    return 0
