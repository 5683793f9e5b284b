"""``/healthz`` (the process answers) and ``/readyz`` (it can do work: store verified and
loaded, Redis reachable). Both are open even when an API key is configured.
"""
from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse

import redis as redis_lib
from api.base import Schema
from api.context import Context, context
from models_store.errors import StoreError
from workers.celery_app import live_workers

router = APIRouter(tags=["health"])


class Health(Schema):
    status: str


class Readiness(Schema):
    status: str
    store: str
    broker: str
    workers: int | None = None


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
    try:
        store = ctx.store.get()
        store_state = f"ok ({len(store.object_ids)} objects, profile {store.manifest.get('profile')})"
    except StoreError as exc:
        ready, store_state = False, str(exc)
    workers = None
    try:
        ctx.redis.ping()
        broker = "ok"
        # Informational: the workers' heartbeats (queued work waits for one to appear).
        workers = len(live_workers(ctx.redis))
    except (redis_lib.RedisError, OSError) as exc:
        ready, broker = False, f"unreachable: {exc}"
    body = Readiness(status="ready" if ready else "not ready", store=store_state, broker=broker, workers=workers)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)
