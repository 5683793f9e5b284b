"""``POST /v1/prototypes/fit`` and ``GET /v1/prototypes``: the [Detry13] prototype dictionary and its fit.

The worker runs ``workers.prototypes.service.fit_cloud`` — the function ``graspdb prototypes
fit`` calls — on the decoded cloud: every prototype aligned to the snapshot by simulated
annealing (eq. 7), collision-free and inside the client's reachability model; the answer's
fits are best first and each ``grasp`` has the classify answer's shape. An empty ``fits``
comes with a ``reason``. ``GET /v1/prototypes`` lists the dictionary (read from the store by
the gateway itself: it is small and needs no worker).
"""
from __future__ import annotations

import numpy as np
from fastapi import Depends
from pydantic import Field, field_validator, model_validator

from api.base import FiniteFloat, FrameId, MessageBody, OutVec3, Pose, Schema, Vec3
from api.classify import GraspOut, SceneCloud, scene_payload
from api.context import Context, context
from api.kinds import Kind, algorithm_router
from graspdb.defaults import DEFAULT_PROTOTYPES_TOP_K, DEFAULT_SEED, MAX_PROTOTYPES_TOP_K
from workers.prototypes.artifacts import load_dictionary


class Workspace(Schema):
    """Where the robot can put the TCP: an axis-aligned box in the cloud's frame, m."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> "Workspace":
        bad = [axis for axis, lo, hi in zip("xyz", self.min, self.max) if lo > hi]
        if bad:
            raise ValueError(f"min.{bad[0]} > max.{bad[0]}: the box is empty")
        return self


class ApproachCone(Schema):
    """Allowed approach directions (hand +z): within ``max_angle_deg`` of ``axis``."""

    axis: Vec3 = Field(description="cone axis [x, y, z] in the cloud's frame (any non-zero length)")
    max_angle_deg: FiniteFloat = Field(default=90.0, gt=0, le=180, description="half-angle, degrees")

    @field_validator("axis")
    @classmethod
    def _nonzero(cls, axis: list[float]) -> list[float]:
        if float(np.linalg.norm(axis)) < 1e-9:
            raise ValueError("must be a non-zero direction")
        return axis


class PrototypeFitRequest(Schema):
    cloud: SceneCloud
    top_k: int = Field(default=DEFAULT_PROTOTYPES_TOP_K, ge=1, le=MAX_PROTOTYPES_TOP_K, description="fits returned, best first")
    workspace: Workspace | None = Field(default=None, description="default: anywhere above the table")
    approach_cone: ApproachCone | None = Field(default=None,
                                               description="default: not from below (90° about −table normal)")
    seed: int = Field(default=DEFAULT_SEED, ge=0, le=2**31 - 1, description="seed of RANSAC and the annealing")
    visibility: bool = Field(default=True, description="the fit scores the prototype surface the sensor should have "
                                                       "seen ([Detry13] eq. 7, Fig. 5g): always on, so only true is "
                                                       "accepted (kept for clients that send it)")

    @field_validator("visibility")
    @classmethod
    def _always_on(cls, value: bool) -> bool:
        if not value:
            raise ValueError("the visibility term is part of the fit score and cannot be turned off; leave it out")
        return value


class PrototypeGraspOut(GraspOut):
    """The classify answer's grasp, from a prototype: executed the same way (``pose`` where the guarded
    approach stops, ``pregrasp``, ``width``); ``score`` is the fit score; no forest scored it."""

    score: FiniteFloat = Field(description="the fit score s*·R (eq. 7) in [0, 1] (not calibrated)")
    forest_probability: FiniteFloat | None = Field(default=None, description="null: no forest scored it")
    standoff: int = Field(description="index of the store stand-off of the prototype's grasp")
    roll: int | None = Field(default=None, description="null: the pose carries its own roll")


class PrototypeFit(Schema):
    prototype_id: str
    preshape: str = Field(description="the prototype's preshape: how the hand is used (top or side)")
    score: FiniteFloat = Field(description="fit score s*·R (eq. 7) in [0, 1]")
    fitted_pose: Pose = Field(description="pose of the prototype's part frame in the cloud's frame")
    grasp: PrototypeGraspOut


class PrototypeFitResponse(Schema):
    fits: list[PrototypeFit]
    frame_id: FrameId = ""
    reason: str | None = Field(default=None, description="why ``fits`` is empty")


class PrototypeOut(Schema):
    id: str
    preshape: str
    roi: int = Field(description="index of the ROI that cut the part (small, medium, long)")
    cluster_size: int
    members: list[int] = Field(description="grasp-example indices of the cluster")
    member_examples: list[int] = Field(description="the store exemplar rows of those examples")
    grasp: Pose = Field(description="hand frame at closing in the part frame")
    standoff: FiniteFloat
    points: list[OutVec3] = Field(description="the part's points, part frame, m (for drawing)")


class PrototypeList(Schema):
    prototypes: list[PrototypeOut]
    preshapes: list[str]
    criterion: str = Field(description="how the number of clusters per preshape was chosen")


def to_payload(request: PrototypeFitRequest, ctx: Context) -> dict:
    return scene_payload(request.cloud, None, ctx) | {
        "top_k": request.top_k,
        "workspace": None if request.workspace is None else request.workspace.model_dump(),
        "approach_cone": None if request.approach_cone is None else request.approach_cone.model_dump(),
        "seed": request.seed,
    }


KIND = Kind(
    name="prototypes",
    path="/v1/prototypes/fit",
    request_model=PrototypeFitRequest,
    response_model=PrototypeFitResponse,
    to_payload=to_payload,
    summary="Fit the prototype dictionary to a snapshot: best-fitting parts and their grasps ([Detry13])",
    stage="prototypes",
)

router = algorithm_router(KIND)


def list_prototypes(ctx: Context = Depends(context)) -> PrototypeList:
    d = load_dictionary(ctx.store.require("prototypes"))
    return PrototypeList(prototypes=[PrototypeOut(**d.describe(i)) for i in range(len(d))],
                         preshapes=d.preshape_names, criterion=d.info["criterion"])


router.add_api_route("/v1/prototypes", list_prototypes, methods=["GET"], response_model=PrototypeList,
                     responses={401: {"model": MessageBody}, 503: {"model": MessageBody}},
                     summary="The prototype dictionary: parts, grasps, clusters", tags=["prototypes"])
