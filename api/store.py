"""The store the service runs against: ``/v1/store``, ``/v1/store/objects[/{id}[/mesh]]``."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Path, Query
from fastapi.responses import FileResponse
from pydantic import ConfigDict, Field

from api.base import PAGE_LIMIT, PAGE_OFFSET, MessageBody, Schema
from api.context import Context, context
from api.errors import error_response

router = APIRouter(prefix="/v1/store", tags=["store"])

OBJECT_ID = Path(max_length=200, description="object id, as listed by /v1/store/objects")
ERRORS = {401: {"model": MessageBody}, 503: {"model": MessageBody}}


class StoreSummary(Schema):
    """The ``graspdb store info --json`` document (further manifest facts may follow)."""

    model_config = ConfigDict(extra="allow")
    objects: int
    object_ids: list[str]
    categories: dict[str, int]
    sets: dict[str, int]
    grasps: int
    positive_fraction: float
    templates: int
    feature_dim: int
    gripper: dict[str, Any]
    format_version: int
    profile: str


class StoreObject(Schema):
    """An object's catalog record (mass properties in the object frame) and its mesh URL."""

    model_config = ConfigDict(extra="allow")
    id: str
    category: str
    set: str
    split: str
    mesh_url: str


class ObjectPage(Schema):
    items: list[StoreObject]
    total: int
    offset: int
    limit: int


def object_out(record: dict) -> StoreObject:
    fields = {k: v for k, v in record.items() if k != "mesh"}
    return StoreObject(**fields, mesh_url=f"/v1/store/objects/{record['id']}/mesh")


@router.get("", response_model=StoreSummary, responses=ERRORS, summary="Summary of the store's manifest")
def store_summary(ctx: Context = Depends(context)) -> dict:
    return ctx.store.get().summary()


@router.get("/objects", response_model=ObjectPage, responses=ERRORS, summary="The store's objects, paged")
def list_objects(
    offset: int = PAGE_OFFSET,
    limit: int = PAGE_LIMIT,
    category: str | None = Query(None, max_length=100, description="only this category"),
    set: str | None = Query(None, max_length=100, description="only this object set"),
    split: str | None = Query(None, max_length=100, description="only this split"),
    ctx: Context = Depends(context),
) -> ObjectPage:
    store = ctx.store.get()
    wanted = {"category": category, "set": set, "split": split}
    records = [
        r for r in (store.object(i) for i in store.object_ids)
        if all(v is None or r.get(k) == v for k, v in wanted.items())
    ]
    page = records[offset: offset + limit]
    return ObjectPage(items=[object_out(r) for r in page], total=len(records), offset=offset, limit=limit)


@router.get(
    "/objects/{object_id}",
    response_model=StoreObject,
    responses={**ERRORS, 404: {"model": MessageBody}},
    summary="One object's catalog record",
)
def get_object(object_id: str = OBJECT_ID, ctx: Context = Depends(context)):
    try:
        return object_out(ctx.store.get().object(object_id))
    except KeyError:
        return error_response(404, f"no object {object_id!r} in the store")


@router.get(
    "/objects/{object_id}/mesh",
    response_class=FileResponse,
    responses={**ERRORS, 404: {"model": MessageBody},
               200: {"content": {"application/x-ply": {}}, "description": "PLY mesh, object frame, metres"}},
    summary="The object's mesh (PLY, object frame, metres)",
)
def get_mesh(object_id: str = OBJECT_ID, ctx: Context = Depends(context)):
    try:
        path = ctx.store.get().mesh_path(object_id)
    except KeyError:
        return error_response(404, f"no object {object_id!r} in the store")
    return FileResponse(path, media_type="application/x-ply", filename=f"{object_id}.ply")
