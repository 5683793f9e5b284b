"""The FastAPI gateway: ``create_app(settings=None)``; ``uvicorn --factory api.app:create_app``.

Routes (docs/service.md, docs/architecture.md): health, store, cloud upload, one endpoint per algorithm kind
(``KIND_MODULES``), and batch jobs over those same kinds; for people, the 3-D viewer
(``/viewer``) and the API docs (``/docs``, ``/redoc``), both served from the package. The
OpenAPI document at ``/openapi.json`` is the contract the tests drive.
"""
from __future__ import annotations

import importlib
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from api import auth, binary, clouds, docs, errors, health, jobs, limits, store, viewer
from api.context import Context, StoreHolder
from api.kinds import Kind
from api.waiter import CompletionWaiter
from graspdb.settings import Settings, get_settings
from workers.broker import MessageStock
from workers.celery_app import async_redis_client, make_celery, redis_client
from workers.jobstore import JobStore

# One module per algorithm kind; each defines KIND and router (see api.kinds).
KIND_MODULES = ("api.affordance", "api.classify", "api.plan", "api.prototypes", "api.retrieve", "api.segment")


def load_kinds() -> tuple[dict[str, Kind], list]:
    modules = [importlib.import_module(name) for name in KIND_MODULES]
    return {m.KIND.name: m.KIND for m in modules}, [m.router for m in modules]


def create_app(settings: Settings | None = None) -> FastAPI:
    """The app for ``settings`` (default: the process's ``GRASPDB_*`` environment)."""
    settings = settings or get_settings()
    kinds, kind_routers = load_kinds()
    redis = redis_client(settings)
    celery = make_celery(settings)
    ctx = Context(
        settings=settings,
        redis=redis,
        jobs=JobStore(redis, settings.job_expiry),
        celery=celery,
        store=StoreHolder(settings),
        waiter=CompletionWaiter(lambda: async_redis_client(settings)),
        stock=MessageStock(celery, settings),
        stages={name: kind.stage for name, kind in kinds.items()},
    )

    @asynccontextmanager
    async def lifespan(_: FastAPI):
        yield
        ctx.waiter.close()

    app = FastAPI(
        title="graspdb",
        version="1",
        summary="Grasp planning against a precomputed grasp database",
        lifespan=lifespan,
        docs_url=None,  # api.docs serves both pages with vendored assets (no CDN)
        redoc_url=None,
    )
    app.state.ctx = ctx
    errors.install(app)
    for router in (health.router, store.router, clouds.router, *kind_routers,
                   jobs.build_router(kinds, settings.max_batch_items), docs.build_router(app), viewer.router):
        app.include_router(router)
    app.mount(viewer.STATIC_URL, viewer.static_files(), name="static")
    binary_paths = binary.cloud_fields(kinds)
    app.add_middleware(binary.BinaryCloudMiddleware, paths=binary_paths)
    # The last added is the outermost: the key is checked before the body is looked at.
    app.add_middleware(limits.BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    api_key = settings.api_key.get_secret_value() if settings.api_key else ""
    if api_key:
        app.add_middleware(auth.APIKeyMiddleware, api_key=api_key)
        _declare_security(app)
    binary.declare(app, binary_paths)
    return app


def _declare_security(app: FastAPI) -> None:
    """Mark every /v1 operation as needing the X-API-Key header in the OpenAPI document."""

    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version, summary=app.summary, routes=app.routes)
            doc.setdefault("components", {})["securitySchemes"] = auth.security_scheme()
            for path, operations in doc["paths"].items():
                if path.startswith(auth.PROTECTED_PREFIX):
                    for operation in operations.values():
                        operation["security"] = [{"ApiKey": []}]
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi
