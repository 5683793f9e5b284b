"""``POST /v1/scenes/segment``: which points are the table and which each object ([Bohg16] Fig. 1).

The segmentation the classify and retrieve workers sample candidates from (``workers.shared.scene``:
RANSAC table plane, DBSCAN clusters above it, same seed), returned per point so a client — the
viewer colouring a cloud by segment, a robot masking its target — sees what the planner saw.
"""
from __future__ import annotations

from pydantic import Field

from api.base import FiniteFloat, FrameId, OutVec3, Schema
from api.classify import SceneCloud, scene_payload
from api.context import Context
from api.kinds import Kind, algorithm_router


class SegmentRequest(Schema):
    cloud: SceneCloud


class TablePlane(Schema):
    """The plane ``normal · p + offset = 0``, normal towards the viewpoint."""

    normal: OutVec3
    offset: FiniteFloat = Field(description="m")


class Cluster(Schema):
    points: int = Field(description="points in the cluster")
    centroid: OutVec3 = Field(description="mean of its points, m")


class SegmentResponse(Schema):
    labels: list[int] = Field(
        description="per point, in the cloud's order: 0 the table, k ≥ 1 object cluster k (largest first), "
                    "-1 neither (noise, or off the table below the objects)")
    table: TablePlane
    clusters: list[Cluster] = Field(description="object clusters, largest first (label = index + 1)")
    frame_id: FrameId = ""


def to_payload(request: SegmentRequest, ctx: Context) -> dict:
    return scene_payload(request.cloud, None, ctx)


KIND = Kind(
    name="segment",
    path="/v1/scenes/segment",
    request_model=SegmentRequest,
    response_model=SegmentResponse,
    to_payload=to_payload,
    summary="Table plane and object clusters of a scene, per point (the planners' segmentation)",
    stage=None,
)

router = algorithm_router(KIND)
