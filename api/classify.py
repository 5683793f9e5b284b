"""``POST /v1/grasps/classify``: ranked grasps of a scene by template classification ([Bohg16]).

The worker runs ``workers.classify.service.classify_cloud`` — the function ``graspdb classify``
calls — on the decoded cloud. Without ``grasps`` it samples ``max_candidates`` template
origins on the objects on the table (× rolls × stand-offs); with ``grasps`` it scores those
hand poses. Poses are in the cloud's frame; ``frame_id`` is echoed.
"""
from __future__ import annotations

import numpy as np
from pydantic import Field

from api.base import FiniteFloat, FrameId, Pose, Schema, Vec3
from api.clouds import CloudIn, decode_cloud
from api.context import Context
from api.kinds import Kind, algorithm_router
from graspdb.defaults import DEFAULT_CANDIDATES, DEFAULT_TOP_K, MAX_CANDIDATES, MAX_CLASSIFY_TOP_K, MAX_GRASPS


class SceneCloud(CloudIn):
    """A depth sensor's view: the cloud (objects and the table they stand on) and where it was seen from."""

    viewpoint: Vec3 = Field(description="sensor origin [x, y, z] in the cloud's frame, m")


class GraspOut(Schema):
    """A grasp a parallel-jaw robot executes: approach to ``pregrasp``, move to ``pose``, close."""

    pose: Pose = Field(description="hand frame at closing, where the guarded approach stops above the table "
                                   "(TCP; +z approach, +x closing)")
    pregrasp: Pose = Field(description="the closing pose backed off along its −z")
    width: FiniteFloat = Field(description="jaw opening to command before the approach, m")
    score: FiniteFloat = Field(description="calibrated success probability (threshold it): the forest's vote "
                                           "share mapped by the store's isotonic calibration")
    forest_probability: FiniteFloat = Field(description="the raw forest vote share p(l = 1 | g, O), [Bohg16] eq. 2")
    depth: FiniteFloat = Field(description="TCP depth behind the surface point the grasp aims at, m "
                                           "(less than the stand-off where the table stopped the approach)")
    standoff: int = Field(description="index of the store stand-off whose forest scored it")
    roll: int | None = Field(description="roll index of a sampled candidate (45° steps); null for a client pose")


class ClassifyRequest(Schema):
    cloud: SceneCloud
    grasps: list[Pose] | None = Field(
        default=None, max_length=MAX_GRASPS,
        description="hand poses at closing to score; default: sample candidates on the objects",
    )
    top_k: int = Field(default=DEFAULT_TOP_K, ge=1, le=MAX_CLASSIFY_TOP_K, description="grasps returned, best first")
    max_candidates: int = Field(
        default=DEFAULT_CANDIDATES, ge=1, le=MAX_CANDIDATES,
        description="template origins sampled on the objects (each × 8 rolls × 2 stand-offs)",
    )


class ClassifyResponse(Schema):
    grasps: list[GraspOut]
    frame_id: FrameId = ""


def scene_payload(cloud: SceneCloud, grasps: list[Pose] | None, ctx: Context) -> dict:
    """The decoded cloud, viewpoint, client poses and frame shared by classify and retrieve."""
    return {
        "points": decode_cloud(cloud, "cloud", ctx),
        "viewpoint": np.asarray(cloud.viewpoint, dtype=np.float64),
        "grasps": None if grasps is None else [g.model_dump() for g in grasps],
        "frame_id": cloud.frame_id,
    }


def to_payload(request: ClassifyRequest, ctx: Context) -> dict:
    return scene_payload(request.cloud, request.grasps, ctx) | {
        "top_k": request.top_k, "max_candidates": request.max_candidates}


KIND = Kind(
    name="classify",
    path="/v1/grasps/classify",
    request_model=ClassifyRequest,
    response_model=ClassifyResponse,
    to_payload=to_payload,
    summary="Ranked parallel-jaw grasps of a scene by template classification ([Bohg16])",
    stage="forests",
)

router = algorithm_router(KIND)
