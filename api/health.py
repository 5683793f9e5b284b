"""``/healthz`` (the process answers) and ``/readyz`` (it can do work: store verified and
loaded, Redis reachable). Both are open even when an API key is configured.

``/readyz`` also reports the live workers and the queue depth against ``max_queued_items``; a
full queue does not make the API unready (every replica shares the queue, so a load balancer
would take them all out at once), it makes submissions answer 503 with ``Retry-After``.
"""
from __future__ import annotations

import redis as redis_lib
from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse
from pydantic import Field

from api.base import Schema
from api.context import Context, context
from models_store.errors import StoreError
from workers.celery_app import live_workers

router = APIRouter(tags=["health"])


class Health(Schema):
    status: str


class BuildProgress(Schema):
    state: str = Field(description="building, failed, or stopped (its process is gone)")
    stage: str = Field(description="objects, then each model stage (forests, affordance, prototypes, fusion)")
    done: int = Field(description="units of the stage done: objects, or stages before this one")
    total: int
    error: str | None = None


class Readiness(Schema):
    status: str
    store: str
    broker: str
    workers: int | None = None
    queued_items: int | None = Field(default=None, description="items accepted and not yet finished")
    max_queued_items: int = Field(description="GRASPDB_MAX_QUEUED_ITEMS: submissions past it get 503")
    build: BuildProgress | None = Field(default=None, description="while no complete store is open: its build's progress")
    serving: list[str] | None = Field(default=None, description="while the store is partial (its build still running): "
                                      "the kinds served already, each once the stage it reads is built")


def build_progress(status: dict | None) -> BuildProgress | None:
    """The recorded build status as the answer's field (None: no build to report)."""
    return None if status is None else BuildProgress(**{k: status.get(k) for k in BuildProgress.model_fields})


@router.get("/healthz", response_model=Health, summary="Liveness")
def healthz() -> Health:
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Readiness,
    responses={503: {"model": Readiness, "description": "store or broker not usable"}},
    summary="Readiness: store verified and loaded, broker reachable",
)
def readyz(ctx: Context = Depends(context)):
    ready = True
    serving = None
    try:
        store = ctx.store.get()
        store_state = f"ok ({len(store.object_ids)} objects, profile {store.manifest.get('profile')})"
        if not store.complete:
            ready, serving = False, ctx.kinds_served(store)
            store_state = (f"partial ({len(store.object_ids)} objects, profile {store.manifest.get('profile')}; "
                           f"stages {', '.join(store.stages) or 'none'} built)")
    except StoreError as exc:
        ready, store_state = False, str(exc)
    workers = depth = None
    try:
        ctx.redis.ping()
        broker = "ok"
        # Informational: the workers' heartbeats (queued work waits for one to appear).
        workers = len(live_workers(ctx.redis))
        depth = ctx.jobs.depth()
    except (redis_lib.RedisError, OSError) as exc:
        ready, broker = False, f"unreachable: {exc}"
    body = Readiness(status="ready" if ready else "not ready", store=store_state, broker=broker, workers=workers,
                     queued_items=depth, max_queued_items=ctx.settings.max_queued_items,
                     build=build_progress(ctx.store.build_status()), serving=serving)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)
