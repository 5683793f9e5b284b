"""Batch jobs: ``POST /v1/jobs``, ``GET /v1/jobs[/{id}]``, ``DELETE /v1/jobs/{id}``, and
``GET /v1/jobs/{id}/items/{index}/inputs`` (what an item was asked, e.g. to draw its cloud).

A job is a list of items ``{"kind", "request"}``, each request validated against its kind's
endpoint schema; results come back per item, in order: that endpoint's answer, ``{"error":
{...}}`` for an item that failed, or ``null`` while it has not run (or never will: cancelled).
Records live in Redis (``workers.jobstore``) for ``job_expiry`` seconds, so they outlive API
restarts and any API replica can answer for any job.
"""

from datetime import datetime
from typing import Annotated, Any, Literal, Union

import numpy as np
from fastapi import APIRouter, Depends, Path
from fastapi.responses import JSONResponse
from pydantic import Field, create_model

from api.base import PAGE_LIMIT, PAGE_OFFSET, MessageBody, Schema, ValidationErrorBody
from api.context import Context, context
from api.errors import error_response
from api.kinds import (
    IDEMPOTENCY_HEADER,
    JobAccepted,
    JobState,
    Kind,
    Progress,
    accepted,
    iso,
    progress_of,
    submit,
)
from graspdb.wire import encode_b64_points
from models_store.errors import InputError
from workers.jobstore import JobRecord

JOB_ID = Path(pattern=r"^[0-9a-f]{32}$", description="job id")
ITEM_INDEX = Path(ge=0, le=10**6, description="item index in the job, from 0")


class JobSummary(Schema):
    id: str
    state: JobState
    kinds: list[str] = Field(description="item kinds, in order")
    progress: Progress
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None


class Job(JobSummary):
    results: list[dict[str, Any] | None] = Field(
        description="per item, in order: the endpoint's answer, {'error': …}, or null if not run"
    )


class JobPage(Schema):
    items: list[JobSummary]
    total: int
    offset: int
    limit: int


class ItemInputs(Schema):
    """A job item's decoded inputs, as its worker reads them.

    Arrays (clouds, the viewpoint) are ``{"b64": base64 of little-endian float32, "shape": […]}``;
    everything else is as the request gave it (``history``, ``top_k`` …).
    """

    kind: str
    inputs: dict[str, Any]


def encode_arrays(node: Any) -> Any:
    """The unpacked item with each numpy array as ``{"b64", "shape"}`` (float32), recursively."""
    if isinstance(node, np.ndarray):
        return {"b64": encode_b64_points(node.reshape(-1)), "shape": list(node.shape)}
    if isinstance(node, dict):
        return {k: encode_arrays(v) for k, v in node.items()}
    if isinstance(node, list):
        return [encode_arrays(v) for v in node]
    return node


def summary(record: JobRecord) -> dict:
    return dict(
        id=record.id,
        state=record.state,
        kinds=record.kinds,
        progress=progress_of(record),
        created_at=iso(record.created_at),
        started_at=iso(record.started_at),
        finished_at=iso(record.finished_at),
    )


def item_model(kind: Kind) -> type[Schema]:
    """``{"kind": "<name>", "request": <the endpoint's body>}`` for one kind."""
    return create_model(
        f"{kind.request_model.__name__}Item",
        __base__=Schema,
        kind=(Literal[kind.name], ...),
        request=(kind.request_model, ...),
    )


def build_router(kinds: dict[str, Kind], max_items: int) -> APIRouter:
    """The jobs routes for the given kinds (the item union lists exactly these)."""
    models = [item_model(k) for k in kinds.values()]
    Item = models[0] if len(models) == 1 else Annotated[Union[tuple(models)], Field(discriminator="kind")]
    JobRequest = create_model(
        "JobRequest",
        __base__=Schema,
        items=(list[Item], Field(min_length=1, max_length=max_items)),  # type: ignore[valid-type]
    )
    router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
    not_found = {404: {"model": MessageBody}, 401: {"model": MessageBody}}

    @router.post(
        "",
        status_code=202,
        response_model=JobAccepted,
        responses={401: {"model": MessageBody}, 413: {"model": MessageBody},
                   422: {"model": ValidationErrorBody}, 503: {"model": MessageBody}},
        summary="Queue a batch of algorithm requests",
    )
    def create_job(
        body: JobRequest,  # type: ignore[valid-type]
        idempotency_key: str | None = IDEMPOTENCY_HEADER,
        ctx: Context = Depends(context),
    ) -> JSONResponse:
        job_id = submit(
            ctx,
            [(kinds[item.kind], item.request) for item in body.items],
            idempotency_key,
            field_prefix=lambda i: f"items.{i}.request.",
        )
        record = ctx.jobs.get(job_id)
        return accepted(job_id, record.state if record is not None else "queued")

    @router.get("", response_model=JobPage, responses={401: {"model": MessageBody}}, summary="List jobs, newest first")
    def list_jobs(
        offset: int = PAGE_OFFSET,
        limit: int = PAGE_LIMIT,
        ctx: Context = Depends(context),
    ) -> JobPage:
        total, records = ctx.jobs.list(offset, limit)
        return JobPage(items=[JobSummary(**summary(r)) for r in records], total=total, offset=offset, limit=limit)

    @router.get("/{job_id}", response_model=Job, responses=not_found, summary="A job's state, progress and results")
    def get_job(job_id: str = JOB_ID, ctx: Context = Depends(context)):
        record = ctx.jobs.get(job_id, with_results=True)
        if record is None:
            return error_response(404, f"no job {job_id} (unknown or expired)")
        return Job(**summary(record), results=record.results)

    @router.get("/{job_id}/items/{index}/inputs", response_model=ItemInputs,
                responses={**not_found, 410: {"model": MessageBody}},
                summary="A job item's decoded inputs (cloud, viewpoint, history, parameters)")
    def get_item_inputs(job_id: str = JOB_ID, index: int = ITEM_INDEX, ctx: Context = Depends(context)):
        record = ctx.jobs.get(job_id)
        if record is None:
            return error_response(404, f"no job {job_id} (unknown or expired)")
        if index >= record.total:
            return error_response(404, f"job {job_id} has {record.total} items, no item {index}")
        try:
            inputs = ctx.jobs.load_item(job_id, index)
        except InputError as exc:  # an uploaded cloud it named expired
            return error_response(410, f"job {job_id} item {index}: {exc.message}")
        if inputs is None:
            return error_response(404, f"no job {job_id} (unknown or expired)")
        return ItemInputs(kind=record.kinds[index], inputs=encode_arrays(inputs))

    @router.delete("/{job_id}", response_model=JobSummary, responses=not_found,
                   summary="Cancel a job: items not yet run are skipped")
    def cancel_job(job_id: str = JOB_ID, ctx: Context = Depends(context)):
        record = ctx.jobs.cancel(job_id)
        if record is None:
            return error_response(404, f"no job {job_id} (unknown or expired)")
        return JobSummary(**summary(record))

    return router
