"""``POST /v1/grasps/plan``: the collaborative grasp planner ([Brook11]), job kind ``plan``.

The worker runs ``workers.fusion.planner.plan_cloud`` — the function ``graspdb plan`` calls —
on the decoded cloud: the largest object on the table is interpreted by every requested
representation (the cluster itself, the recognition hypotheses against the store, the
template classifier, the exploration history when attempts are sent) and the pooled
candidates are ranked by their calibrated ``score`` (fitted on validation objects over eq. 1's
terms; ``confidence`` stays eq. 1). ``naive: true`` is the paper's naive
planner (the top recognition result's store grasps with quality > 0.9). ``exclude_objects``
removes store models from recognition and regression ([Brook11]'s novel-object condition).

Validation here, before anything is queued: representation names (the enum is the planner's
names, ``workers.fusion.names``, which imports none of the planner's numerics), store object ids, and a naive
request excluding every model (422 naming the field). A history entry's impossible force or
torque and a cluster with too few points are refused by the worker, also with a 422 naming
the field. Poses are in the cloud's frame; ``frame_id`` is echoed.
"""
from __future__ import annotations

from typing import Literal

from pydantic import Field

from api.affordance import MAX_HISTORY, Attempt
from api.base import FiniteFloat, FrameId, Pose, Schema
from api.classify import SceneCloud, scene_payload
from api.context import Context
from api.kinds import Kind, algorithm_router
from graspdb.defaults import DEFAULT_TOP_K, MAX_PLAN_TOP_K
from models_store.errors import InputError, StoreError
from workers.fusion.names import REPRESENTATIONS

RepresentationName = Literal[REPRESENTATIONS]  # type: ignore[valid-type]
MAX_EXCLUDED = 10_000


class PlannedGrasp(Schema):
    """A grasp a parallel-jaw robot executes, with why the planner chose it."""

    pose: Pose = Field(description="hand frame at closing (TCP; +z approach, +x closing)")
    pregrasp: Pose = Field(description="the closing pose backed off along its −z")
    width: FiniteFloat = Field(description="jaw opening to command before the approach, m")
    score: FiniteFloat = Field(
        description="calibrated success probability (fitted on validation objects over eq. 1's terms; the grasps "
                    "are ranked by it); the naive planner: the store label")
    confidence: FiniteFloat = Field(
        description="C(s|g,o) = Σ_r C(r|o)·C(s|g,r), [Brook11] eq. 1, over the representations with information "
                    "near the grasp (weights renormalised over them)")
    contributions: dict[str, FiniteFloat] = Field(
        description="per representation, its share of the confidence (they sum to it; 0 where it abstains)")
    source: dict[str, str | int] = Field(
        description="which representation proposed it and the store ids it came from (object_id, grasp, …)")
    hypotheses: dict[str, FiniteFloat] = Field(
        description="per recognition hypothesis (store object id), its share of the recognition contribution")


class Hypothesis(Schema):
    """A recognition result: a store model placed on the observed cluster."""

    object_id: str
    probability: FiniteFloat = Field(description="calibrated P(this model is the object | raw score)")
    pose: Pose = Field(description="the model's object frame in the cloud's frame")
    score: FiniteFloat = Field(description="raw score: mean distance of the cluster to the model surface, m")
    resting_pose: int = Field(description="store resting pose index it was matched in (−1: one the store did not render)")


class PlanRequest(Schema):
    cloud: SceneCloud
    representations: list[RepresentationName] | None = Field(  # type: ignore[valid-type]
        default=None, min_length=1,
        description="representations fused (default: every one whose skill the store measured at 0.05 or more, "
                    "see the answer's confidences; history needs attempts)")
    naive: bool = Field(default=False, description="[Brook11]'s naive planner instead of the collaborative one")
    exclude_objects: list[str] = Field(default_factory=list, max_length=MAX_EXCLUDED,
                                       description="store object ids removed from recognition and regression")
    history: list[Attempt] = Field(default_factory=list, max_length=MAX_HISTORY,
                                   description="earlier grasp attempts on this object ([Veres20] conventions)")
    top_k: int = Field(default=DEFAULT_TOP_K, ge=1, le=MAX_PLAN_TOP_K, description="grasps returned, best first")


class PlanResponse(Schema):
    grasps: list[PlannedGrasp]
    hypotheses: list[Hypothesis]
    confidences: dict[str, FiniteFloat] = Field(
        description="normalised C(r|o) of every representation fused (naive: the top hypothesis, 1)")
    reason: str | None = Field(default=None, description="why grasps is empty")
    frame_id: FrameId = ""


def check_excluded(request: PlanRequest, ctx: Context) -> None:
    """Unknown ids, and a naive request excluding every model, are refused before queuing."""
    try:
        known = set(ctx.store.get().object_ids)
    except StoreError:
        return  # the worker checks again against the store it serves from
    for i, object_id in enumerate(request.exclude_objects):
        if object_id not in known:
            raise InputError(f"exclude_objects.{i}", f"unknown store object {object_id!r}")
    if request.naive and known <= set(request.exclude_objects):
        raise InputError("exclude_objects", "excludes every store model: the naive planner has nothing to recognise")


def to_payload(request: PlanRequest, ctx: Context) -> dict:
    check_excluded(request, ctx)
    return scene_payload(request.cloud, None, ctx) | {
        "representations": request.representations, "naive": request.naive,
        "exclude_objects": list(request.exclude_objects), "history": [a.model_dump() for a in request.history],
        "top_k": request.top_k}


KIND = Kind(
    name="plan",
    path="/v1/grasps/plan",
    request_model=PlanRequest,
    response_model=PlanResponse,
    to_payload=to_payload,
    summary="Collaborative grasp planning: every representation fused into one calibrated ranking ([Brook11])",
    stage="fusion",
)

router = algorithm_router(KIND)
