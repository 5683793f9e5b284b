"""The algorithm kinds the service runs, and what every algorithm endpoint shares.

A kind is one route module ``api/<kind>.py`` (its request/response schemas, a ``to_payload``
that decodes clouds into arrays, ``KIND = Kind(...)`` and ``router = algorithm_router(KIND)``)
plus one handler in ``workers/tasks.py`` (``@kind("<name>")``). ``api.app.KIND_MODULES`` lists
the route modules; the job item ``kind`` enum of ``POST /v1/jobs`` is built from them, so it
only ever names kinds that exist.

Every algorithm endpoint queues its request as a one-item job and waits up to ``?wait=``
seconds (default ``wait_default``, at most ``wait_max``): done in time → ``200`` with the
answer; not yet → ``202`` with ``Location: /v1/jobs/{id}`` and ``Retry-After``.
"""

import hashlib
import json
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Callable, Literal, NamedTuple

from fastapi import APIRouter, Body, Depends, Header, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response
from pydantic import Field
from starlette.background import BackgroundTask

from api.base import MessageBody, Schema, ValidationErrorBody
from api.context import Context, context
from api.errors import error_response, field_loc
from api.waiter import Watch
from models_store.errors import InputError
from workers.broker import QUEUE, task_messages
from workers.celery_app import enqueue
from workers.jobstore import JobRecord, is_error_result

JobState = Literal["queued", "running", "done", "cancelled"]


@dataclass(frozen=True)
class Kind:
    """One algorithm the workers run.

    Attributes
    ----------
    name : str
        The job item ``kind`` and the worker handler's name.
    path : str
        Its endpoint, e.g. ``/v1/affordance``.
    request_model, response_model : pydantic models
        The endpoint's body and answer (the job item's ``request`` and result).
    to_payload : callable ``(request_model, Context) -> dict``
        Decodes the request's clouds into numpy arrays (``api.clouds``); raises InputError
        naming the field relative to the request body.
    summary : str
        One line for the OpenAPI document.
    stage : str or None
        The store's model stage its worker reads (None: only the objects): while a build runs,
        the kind is served once that stage is built.
    """

    name: str
    path: str
    request_model: type[Schema]
    response_model: type[Schema]
    to_payload: Callable[[Schema, Context], dict]
    summary: str
    stage: str | None


class JobAccepted(Schema):
    """A queued job (202): poll ``location``."""

    id: str
    state: JobState
    location: str


RETRY_AFTER_SECONDS = 1
# Answers up to this size are validated in the event loop; a larger one (a retrieval's sampled
# shapes, MBs) in the thread pool, so it does not hold up the other requests.
LOOP_ANSWER_BYTES = 256 * 1024

IDEMPOTENCY_HEADER = Header(
    default=None,
    alias="Idempotency-Key",
    max_length=200,
    description="Same key and same body → the same job; same key, different body → 422",
)


def iso(ts: float | None) -> datetime | None:
    return None if ts is None else datetime.fromtimestamp(ts, tz=timezone.utc)


def body_digest(kinds_requests: list[tuple[Kind, Schema]]) -> str:
    """SHA-256 of the canonical JSON of the validated requests (key order, spacing ignored)."""
    doc = [[k.name, r.model_dump(mode="json")] for k, r in kinds_requests]
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def submit(
    ctx: Context,
    kinds_requests: list[tuple[Kind, Schema]],
    idempotency_key: str | None,
    field_prefix: Callable[[int], str] = lambda i: "",
    new_id: str | None = None,
    messages: list[tuple[str, bytes]] | None = None,
) -> str:
    """Decode, record and enqueue a job; returns its id (``new_id`` if given, when the job is new).

    The job's task messages are pushed by the script that writes it (``workers.broker``), so a
    job is never written without them; with a broker that cannot hand them over they are
    published after it. ``messages`` are ones built ahead for job ``new_id``
    (:class:`workers.broker.MessageStock`), used when the job gets that id.

    Raises InputError (field prefixed per item with ``field_prefix(i)``) for a bad cloud,
    IdempotencyConflict when the key was used with another body, and QueueFull (nothing
    written) when the job's items would take the queue past ``max_queued_items``; a batch
    larger than that limit could never be admitted and is an InputError on ``items``. A
    replayed key returns the first job; when the first request died before writing it, this
    one writes and enqueues it; when the job is unfinished with nothing queued (its messages
    were lost, or published separately and the first request died before), this one enqueues
    its missing items. Tasks are idempotent, so an item enqueued twice runs once.
    """
    # Every worker reads the store: while it lacks a stage a kind reads (still being built, say)
    # the submission is refused with 503, Retry-After and the build's progress, and no job is written.
    for stage in dict.fromkeys(k.stage for k, _ in kinds_requests):
        ctx.store.require(stage)
    limit = ctx.settings.max_queued_items
    if len(kinds_requests) > limit:
        raise InputError("items", f"{len(kinds_requests)} items are more than the queue holds "
                                  f"(max_queued_items {limit}); split the batch")
    payloads = []
    for i, (kind, request) in enumerate(kinds_requests):
        try:
            payloads.append(kind.to_payload(request, ctx))
        except InputError as exc:
            raise InputError(field_prefix(i) + exc.field, exc.message) from None
    kinds = [k.name for k, _ in kinds_requests]
    digest = "" if idempotency_key is None else body_digest(kinds_requests)  # only to compare a replayed key's body
    job_id = new_id or uuid.uuid4().hex
    if idempotency_key is not None:
        job_id, _ = ctx.jobs.reserve_idempotency(idempotency_key, digest, job_id)
    if messages is None or job_id != new_id:
        messages = task_messages(ctx.celery, ctx.settings, job_id, kinds, range(len(payloads)))
    if ctx.jobs.create(job_id, kinds, payloads, digest, if_absent=idempotency_key is not None, max_queued=limit,
                       messages=messages or ()):
        pending = range(len(payloads)) if messages is None else ()
    else:  # a replayed key's job exists
        record = ctx.jobs.get(job_id)
        if record is None or record.state in ("done", "cancelled") or ctx.redis.llen(QUEUE):
            return job_id
        pending = ctx.jobs.missing(job_id, record.total)
    enqueue(ctx.celery, ctx.settings, job_id, kinds, pending)
    return job_id


class Finished(NamedTuple):
    """A one-item job that ended: its stored result JSON, or None when it was cancelled before it ran."""

    raw: bytes | None


async def wait_for_item(ctx: Context, job_id: str, timeout: float, watch: Watch | None = None) -> Finished | None:
    """One-item job ``job_id`` once it has ended; None after ``timeout`` seconds.

    Waits on the process's job-events subscription (:class:`api.waiter.CompletionWaiter`); the
    message that wakes it is the result itself. Without ``watch`` it registers, then looks at
    the job, so a result written before the registration is found by the look. A ``watch``
    registered before the job was written cannot miss its message, so the first look is
    skipped (it would only compete with the worker for the machine). Either way it re-looks at
    least once a second.
    """
    if watch is None:
        with ctx.waiter.watching(job_id) as watch:
            return await _wait(ctx, job_id, timeout, watch, look=True)
    return await _wait(ctx, job_id, timeout, watch, look=False)


async def _wait(ctx: Context, job_id: str, timeout: float, watch: Watch, look: bool) -> Finished | None:
    deadline = time.monotonic() + timeout
    while True:
        if watch.message is not None and watch.message.startswith(b"{"):
            return Finished(watch.message)
        if look:
            record = await run_in_threadpool(ctx.jobs.get, job_id, with_results=True)
            if record is None:
                return None
            if record.state == "done":
                return Finished(record.raw_results[0])
            if record.state == "cancelled":
                return Finished(None)
        look = True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        await watch.wait(min(remaining, ctx.waiter.recheck_after()))


def accepted(job_id: str, state: JobState = "queued") -> JSONResponse:
    location = f"/v1/jobs/{job_id}"
    return JSONResponse(
        JobAccepted(id=job_id, state=state, location=location).model_dump(),
        status_code=202,
        headers={"Location": location, "Retry-After": str(RETRY_AFTER_SECONDS)},
    )


def item_response(raw: bytes | None, response_model: type[Schema]):
    """An item's stored result JSON (None: cancelled before it ran) as the endpoint's HTTP answer.

    An answer is validated against ``response_model`` and written from it by pydantic's own
    JSON parser and serialiser (the contract is kept, as FastAPI's response validation keeps
    it) and returned as a finished response, so FastAPI does not convert and validate it again.
    """
    if raw is None:
        return error_response(409, "the job was cancelled before this item ran")
    if not is_error_result(raw):
        return Response(response_model.model_validate_json(raw).model_dump_json(), media_type="application/json")
    error = json.loads(raw)["error"]
    if error.get("type") == "input_error":
        return JSONResponse(
            {"detail": [{"loc": field_loc(error["field"]), "msg": error["message"], "type": "value_error"}]},
            status_code=422,
        )
    if error.get("type") == "store_error":
        return error_response(503, f"store unavailable: {error.get('message')}", {"Retry-After": "10"})
    if error.get("type") == "timeout":  # the worker behind the gateway did not answer in time
        return error_response(504, error.get("message", "the item ran past its time limit"))
    return error_response(500, error.get("message", "internal error"))


COMMON_RESPONSES = {
    202: {"model": JobAccepted, "description": "Not done within ?wait=: poll Location"},
    401: {"model": MessageBody},
    409: {"model": MessageBody, "description": "The job was cancelled"},
    413: {"model": MessageBody},
    422: {"model": ValidationErrorBody},
    503: {"model": MessageBody, "description": "Redis or the store is unavailable, or the queue is full"},
    504: {"model": MessageBody, "description": "The item ran past its kind's time limit"},
}


def wait_query(ctx: Context, wait: float | None) -> float:
    return min(ctx.settings.wait_default if wait is None else wait, ctx.settings.wait_max)


WAIT_QUERY = Query(
    default=None,
    ge=0,
    le=3600,
    description="Seconds to wait for the answer before replying 202 (default wait_default, capped at wait_max)",
)


def algorithm_router(kind: Kind) -> APIRouter:
    """The ``POST kind.path`` route: queue one item, answer inline when it is done in time."""
    router = APIRouter(tags=[kind.name])
    request_model = kind.request_model

    async def endpoint(
        body: request_model = Body(...),  # type: ignore[valid-type]
        wait: float | None = WAIT_QUERY,
        idempotency_key: str | None = IDEMPOTENCY_HEADER,
        ctx: Context = Depends(context),
    ):
        timeout = wait_query(ctx, wait)
        if timeout <= 0:
            return accepted(await run_in_threadpool(submit, ctx, [(kind, body)], idempotency_key))
        await ctx.waiter.until_subscribed()
        new_id, messages = ctx.stock.take(kind.name)
        with ctx.waiter.watching(new_id) as watch:  # before the job exists: its message cannot slip past
            job_id = await run_in_threadpool(submit, ctx, [(kind, body)], idempotency_key, new_id=new_id,
                                             messages=messages)
            finished = await wait_for_item(ctx, job_id, timeout, watch if job_id == new_id else None)
        if finished is None:
            response = accepted(job_id)
        elif finished.raw is not None and len(finished.raw) > LOOP_ANSWER_BYTES:
            response = await run_in_threadpool(item_response, finished.raw, kind.response_model)
        else:
            response = item_response(finished.raw, kind.response_model)
        response.background = BackgroundTask(ctx.stock.refill, kind.name)  # the next request's message, once answered
        return response

    router.add_api_route(
        kind.path,
        endpoint,
        methods=["POST"],
        response_model=kind.response_model,
        responses=COMMON_RESPONSES,
        summary=kind.summary,
        name=kind.name,
    )
    return router


class Progress(Schema):
    done: int = Field(ge=0)
    total: int = Field(ge=0)


def progress_of(record: JobRecord) -> Progress:
    return Progress(done=record.done, total=record.total)

