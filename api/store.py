"""The store the service runs against: ``/v1/store``, ``/v1/store/objects[/{id}[/mesh]]``, and
the synthetic partial views it was built from: ``/v1/store/views`` (listed across objects,
e.g. ``?split=test``) and ``/v1/store/objects/{id}/views/{view}`` (one view's cloud).

A view is what the build's depth-sensor model saw of the object standing on the table
(``models_store.build.pipeline``): the cloud in the table frame (z up, metres) with its viewpoint, i.e.
a ready ``cloud`` for ``POST /v1/grasps/classify`` — the held-out ``test`` split's views are
scenes the forests never trained on.
"""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Path, Query
from fastapi.responses import FileResponse
from pydantic import ConfigDict, Field

from api.base import PAGE_LIMIT, PAGE_OFFSET, MessageBody, OutVec3, Row4, Schema
from api.context import Context, context
from api.errors import error_response
from graspdb.wire import encode_b64_points
from models_store.store import Store

router = APIRouter(prefix="/v1/store", tags=["store"])

OBJECT_ID = Path(max_length=200, description="object id, as listed by /v1/store/objects")
VIEW_INDEX = Path(ge=0, le=10**6, description="view index of the object, as listed by /v1/store/views")
#: The frame of every stored view: the table's, z up, origin on the table under the object.
VIEW_FRAME = "table"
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


def matching_objects(store: Store, **wanted: str | None) -> list[dict]:
    """The catalog records whose fields equal every given (not None) value, in store order."""
    return [r for r in (store.object(i) for i in store.object_ids)
            if all(v is None or r.get(k) == v for k, v in wanted.items())]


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
    records = matching_objects(ctx.store.get(), category=category, set=set, split=split)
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


class ViewSummary(Schema):
    """One synthetic partial view of a store object."""

    object_id: str
    category: str
    set: str
    split: str
    view: int = Field(description="view index of the object")
    viewpoint: OutVec3 = Field(description="sensor origin, table frame, m")
    points: int = Field(description="points in the view's cloud")
    url: str = Field(description="GET it for the cloud")


class ViewPage(Schema):
    items: list[ViewSummary]
    total: int
    offset: int
    limit: int


class StoreView(ViewSummary):
    """A view's cloud, as a classify/retrieve ``cloud`` takes it (``points_b64`` + ``viewpoint``)."""

    frame_id: str = Field(description="always 'table': z up, metres")
    points_b64: str = Field(description="base64 of little-endian float32 N×3, table frame, m")
    object_transform: list[Row4] = Field(
        min_length=4, max_length=4, description="4×4 T_table_object: where the object's mesh stood")


def object_views(store: Store, record: dict) -> list[ViewSummary]:
    """Every view of one object, in view order."""
    object_id = record["id"]
    offsets = store.object_array(object_id, "view_offsets")
    viewpoints = store.object_array(object_id, "view_viewpoint")
    return [
        ViewSummary(object_id=object_id, category=record["category"], set=record["set"], split=record["split"],
                    view=v, viewpoint=viewpoints[v].tolist(), points=int(offsets[v + 1] - offsets[v]),
                    url=f"/v1/store/objects/{object_id}/views/{v}")
        for v in range(len(viewpoints))
    ]


@router.get("/views", response_model=ViewPage, responses=ERRORS,
            summary="The store's synthetic partial views (clouds with their viewpoint), paged")
def list_views(
    offset: int = PAGE_OFFSET,
    limit: int = PAGE_LIMIT,
    category: str | None = Query(None, max_length=100, description="only this category"),
    set: str | None = Query(None, max_length=100, description="only this object set"),
    split: str | None = Query(None, max_length=100, description="only this split (e.g. test: never trained on)"),
    ctx: Context = Depends(context),
) -> ViewPage:
    store = ctx.store.get()
    views = [view for r in matching_objects(store, category=category, set=set, split=split)
             for view in object_views(store, r)]
    return ViewPage(items=views[offset: offset + limit], total=len(views), offset=offset, limit=limit)


@router.get(
    "/objects/{object_id}/views/{view}",
    response_model=StoreView,
    responses={**ERRORS, 404: {"model": MessageBody}},
    summary="One synthetic partial view's cloud and viewpoint (table frame)",
)
def get_view(object_id: str = OBJECT_ID, view: int = VIEW_INDEX, ctx: Context = Depends(context)):
    store = ctx.store.get()
    try:
        record = store.object(object_id)
    except KeyError:
        return error_response(404, f"no object {object_id!r} in the store")
    views = object_views(store, record)
    if view >= len(views):
        return error_response(404, f"object {object_id!r} has {len(views)} views (0…{len(views) - 1}), not {view}")
    offsets = store.object_array(object_id, "view_offsets")
    points = store.object_array(object_id, "view_points")[offsets[view]: offsets[view + 1]]
    return StoreView(**views[view].model_dump(), frame_id=VIEW_FRAME, points_b64=encode_b64_points(points),
                     object_transform=store.object_array(object_id, "view_pose")[view].tolist())
