"""``POST /v1/affordance``: where a top-down suction grasp will hold, given earlier attempts ([Veres20]).

Wire convention (issue 5): positions in the request's frame (the table frame, z up), metres;
``force`` is the force the object exerts on the gripper (≈ (0, 0, −m·g) while held), newtons;
``torque`` = r × F about the grasp point, N·m. The worker runs
``workers.affordance.service.predict_affordance``; physically absurd readings are refused there
with a 422 naming the attempt's field.
"""
from __future__ import annotations

from pydantic import Field

from api.base import FiniteFloat, FrameId, Matrix3, OutVec3, Schema, Vec3
from api.clouds import CloudIn, decode_cloud, decode_points_list
from api.context import Context
from api.kinds import Kind, algorithm_router

MAX_HISTORY = 1000


class Attempt(Schema):
    """One earlier grasp attempt at ``position``: the wrist reading at the end of the lift."""

    position: Vec3 = Field(description="grasp point [x, y, z], m")
    force: Vec3 = Field(description="force of the object on the gripper [fx, fy, fz], N")
    torque: Vec3 = Field(description="torque about the grasp point [tx, ty, tz], N·m")
    success: bool = Field(description="whether the object held")


class AffordanceRequest(Schema):
    object: CloudIn = Field(description="the object's top-surface points")
    history: list[Attempt] = Field(default_factory=list, max_length=MAX_HISTORY)
    query_points: list[Vec3] | None = Field(
        default=None, description="points to score; default: every object point"
    )


class CenterOfMass(Schema):
    position: OutVec3 = Field(description="estimated centre of mass, m")
    covariance: Matrix3 = Field(description="its 3×3 covariance, m²")


class Mass(Schema):
    value: FiniteFloat = Field(description="kg")
    std: FiniteFloat = Field(description="kg")


class AffordanceResponse(Schema):
    probabilities: list[FiniteFloat] = Field(
        description="success probability per query point (or per object point when none given)"
    )
    com: CenterOfMass
    mass: Mass
    next_best: OutVec3 = Field(description="the most informative point to try next")
    frame_id: FrameId = ""


def to_payload(request: AffordanceRequest, ctx: Context) -> dict:
    return {
        "object_points": decode_cloud(request.object, "object", ctx),
        "history": [a.model_dump() for a in request.history],
        "query_points": decode_points_list(request.query_points, "query_points", ctx),
        "frame_id": request.object.frame_id,
    }


KIND = Kind(
    name="affordance",
    path="/v1/affordance",
    request_model=AffordanceRequest,
    response_model=AffordanceResponse,
    to_payload=to_payload,
    summary="Suction-grasp success probabilities, centre of mass and mass from an exploration history",
    stage="affordance",
)

router = algorithm_router(KIND)
