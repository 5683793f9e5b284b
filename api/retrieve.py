"""``POST /v1/shapes/retrieve``: the store objects locally similar to a grasp, placed in the scene ([Bohg16] §IV-D).

The worker runs ``workers.classify.retrieval.retrieve_cloud`` — the function ``graspdb retrieve``
calls. For each grasp (default: the scene's top classified one) the answer lists the
retrieved exemplars with their weight and the 4×4 transform placing their object's mesh
(``GET /v1/store/objects/{object_id}/mesh``, object frame) in the cloud's frame, the category
distribution, and optionally points sampled from the shape distribution.
"""
from __future__ import annotations

from pydantic import Field

from api.base import FiniteFloat, FrameId, OutVec3, Pose, Row4, Schema
from api.classify import GraspOut, SceneCloud, scene_payload
from api.context import Context
from api.kinds import Kind, algorithm_router
from graspdb.defaults import (
    DEFAULT_CANDIDATES,
    DEFAULT_EXEMPLARS,
    DEFAULT_SAMPLE_POINTS,
    MAX_CANDIDATES,
    MAX_EXEMPLARS,
    MAX_GRASPS,
    MAX_SAMPLE_POINTS,
)


class RetrieveRequest(Schema):
    cloud: SceneCloud
    grasps: list[Pose] | None = Field(
        default=None, max_length=MAX_GRASPS,
        description="hand poses at closing to retrieve for; default: the top classified grasp",
    )
    positive_only: bool = Field(default=False, description="keep only exemplars with a positive grasp label ([Bohg16] Fig. 9)")
    sample_points: int = Field(default=DEFAULT_SAMPLE_POINTS, ge=0, le=MAX_SAMPLE_POINTS,
                               description="points to sample from each shape distribution")
    max_exemplars: int = Field(default=DEFAULT_EXEMPLARS, ge=0, le=MAX_EXEMPLARS,
                               description="exemplars listed per result (heaviest first)")
    max_candidates: int = Field(default=DEFAULT_CANDIDATES, ge=1, le=MAX_CANDIDATES,
                                description="candidates sampled to find the top grasp when grasps is not given")


class Exemplar(Schema):
    """A retrieved training exemplar: its object placed so that its grasp lies on the query grasp."""

    object_id: str
    category: str
    set: str = Field(description="[Bohg16] object set")
    view: int = Field(description="synthetic view of the object the template came from")
    weight: FiniteFloat = Field(description="fraction of the trees whose reached leaf holds it")
    label: int = Field(description="its grasp's label at the query's stand-off")
    probability: FiniteFloat = Field(description="its grasp's success probability (labeller)")
    transform: list[Row4] = Field(
        min_length=4, max_length=4, description="4×4 T_query_object: object-frame mesh → the cloud's frame")


class RetrievalResult(Schema):
    grasp: GraspOut
    exemplars: list[Exemplar]
    n_exemplars: int = Field(description="size of the retrieved set (exemplars lists at most max_exemplars)")
    categories: dict[str, FiniteFloat] = Field(description="category → share of the weight")
    points: list[OutVec3] = Field(description="samples of the shape distribution, the cloud's frame, m")


class RetrieveResponse(Schema):
    results: list[RetrievalResult]
    frame_id: FrameId = ""


def to_payload(request: RetrieveRequest, ctx: Context) -> dict:
    return scene_payload(request.cloud, request.grasps, ctx) | {
        "positive_only": request.positive_only, "sample_points": request.sample_points,
        "max_exemplars": request.max_exemplars, "max_candidates": request.max_candidates}


KIND = Kind(
    name="retrieve",
    path="/v1/shapes/retrieve",
    request_model=RetrieveRequest,
    response_model=RetrieveResponse,
    to_payload=to_payload,
    summary="Locally similar store objects of a grasp, placed in the scene ([Bohg16] shape retrieval)",
    stage="forests",
)

router = algorithm_router(KIND)
