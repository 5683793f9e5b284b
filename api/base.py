"""Shared pydantic building blocks of the wire contract (ROS conventions, docs/architecture.md).

Every float on the wire is finite (``allow_inf_nan=False``), unknown fields are refused (a typo
is a 422, not a silently ignored option), positions are ``[x, y, z]`` in metres and
orientations ``[x, y, z, w]`` quaternions.
"""
from __future__ import annotations

from typing import Annotated

from fastapi import Query
from pydantic import BaseModel, ConfigDict, Field

# Coordinates, forces and torques beyond this are not a robot's numbers but overflow bait
# (squared, 1e308 is inf): refused at the edge.
MAX_MAGNITUDE = 1e4

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Component = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]
Vec3 = Annotated[list[Component], Field(min_length=3, max_length=3, description=f"[x, y, z], |each| ≤ {MAX_MAGNITUDE:g}")]
Quaternion = Annotated[
    list[Component], Field(min_length=4, max_length=4, description="[x, y, z, w] (ROS order)")
]
# Answers are finite but not bounded like inputs: a covariance (m²) or a shape sampled around
# a query near the bound may exceed ±MAX_MAGNITUDE, and an answer must never fail its own schema.
OutVec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3, description="[x, y, z]")]
Matrix3 = Annotated[list[OutVec3], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]
# Paging of every list endpoint (the bound keeps an offset inside Redis's 64-bit indices).
MAX_OFFSET = 10**9
PAGE_OFFSET = Query(0, ge=0, le=MAX_OFFSET, description="items to skip")
PAGE_LIMIT = Query(50, ge=1, le=500, description="items per page")

FrameId = Annotated[str, Field(max_length=256, description="ROS frame the positions are in; echoed back")]


class Schema(BaseModel):
    """Base of every request and response model."""

    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class Pose(Schema):
    """A pose in the request's frame: position (m) and unit quaternion [x, y, z, w]."""

    position: Vec3
    orientation: Quaternion


class ErrorItem(Schema):
    loc: list[str | int]
    msg: str
    type: str


class ValidationErrorBody(Schema):
    """Body of every 422: FastAPI's shape, so input and algorithm errors read alike."""

    detail: list[ErrorItem]


class MessageBody(Schema):
    """Body of 401/404/409/413/503: one readable sentence."""

    detail: str
