"""Exception handlers: every client mistake is a 4xx that names what was wrong, never a 500.

- request validation → 422 with ``loc``/``msg``/``type`` per error (the input is not echoed);
- :class:`InputError` → 422 in FastAPI's validation shape, ``loc`` = ``["body", *field path]``;
- :class:`IdempotencyConflict` → 422 on the ``Idempotency-Key`` header;
- :class:`StoreError` → 503 (the store is missing, half-written or tampered: an operator fix);
- :class:`QueueFull` → 503 with ``Retry-After`` (admission control: the job was not written);
- Redis / broker unreachable → 503 with ``Retry-After`` (clients retry; the API recovers by
  itself when Redis is back).
"""
from __future__ import annotations

import logging
import re

import redis as redis_lib
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from kombu.exceptions import OperationalError

from models_store.errors import InputError, StoreError
from workers.jobstore import IdempotencyConflict, QueueFull

log = logging.getLogger("graspdb.api")

UNAVAILABLE_RETRY_AFTER = 2
# A full queue drains at the workers' pace (tens of items a second here): a few seconds lets a
# retry find room without clients hammering the gateway.
QUEUE_FULL_RETRY_AFTER = 5


def error_response(status: int, message: str, headers: dict | None = None) -> JSONResponse:
    return JSONResponse({"detail": message}, status_code=status, headers=headers)


def field_loc(field: str, root: str = "body") -> list[str | int]:
    """``"items.2.request.history[0].force"`` → ``["body", "items", 2, "request", "history", 0, "force"]``."""
    return [root, *(int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", field))]


def error_loc(error: dict) -> list:
    """A pydantic error's location; a wrong or missing job item ``kind`` is located at the
    discriminator itself (``["body", "items", 2, "kind"]``), not at the whole item."""
    loc = list(error["loc"])
    if error["type"] in ("union_tag_invalid", "union_tag_not_found"):
        loc.append(str(error.get("ctx", {}).get("discriminator", "")).strip("'"))
    return loc


def validation_error(loc: list, message: str) -> JSONResponse:
    return JSONResponse({"detail": [{"loc": loc, "msg": message, "type": "value_error"}]}, status_code=422)


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's default echoes each offending input, which may be NaN (not JSON) or megabytes.
        detail = [{"loc": error_loc(e), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(InputError)
    async def _input(_: Request, exc: InputError) -> JSONResponse:
        return validation_error(field_loc(exc.field), exc.message)

    @app.exception_handler(IdempotencyConflict)
    async def _idempotency(_: Request, exc: IdempotencyConflict) -> JSONResponse:
        return validation_error(
            ["header", "Idempotency-Key"],
            f"key {exc.args[0]!r} was already used with a different request body",
        )

    @app.exception_handler(QueueFull)
    async def _queue_full(_: Request, exc: QueueFull) -> JSONResponse:
        return error_response(
            503, f"queue full: {exc}; nothing was accepted, retry later",
            {"Retry-After": str(QUEUE_FULL_RETRY_AFTER)},
        )

    @app.exception_handler(StoreError)
    async def _store(_: Request, exc: StoreError) -> JSONResponse:
        log.error("store unavailable: %s", exc)
        return error_response(503, f"store unavailable: {exc}", {"Retry-After": "10"})

    async def _unavailable(_: Request, exc: Exception) -> JSONResponse:
        log.warning("broker unavailable: %s", exc)
        return error_response(
            503, "job queue unavailable (Redis unreachable); retry shortly",
            {"Retry-After": str(UNAVAILABLE_RETRY_AFTER)},
        )

    for exc_type in (redis_lib.ConnectionError, redis_lib.TimeoutError, OperationalError):
        app.add_exception_handler(exc_type, _unavailable)
