"""Celery tasks: one generic task runs any job item; one handler per algorithm kind.

The task is thin (docs/architecture.md, a request's path): load the item's request from Redis
(arrays included), call the kind's pure function, encode its answer as JSON and write it into
the job record once. A handler is ``handler(resources, request) -> dict`` registered with
:func:`kind`; the API side of the same kind lives in ``api/<kind>.py``.

An item's outcome is the answer (JSON, finite numbers only) or ``{"error": {"type": ...}}`` with
type ``input_error`` (422, naming the field), ``store_error`` (503), ``internal_error`` (500,
recorded, not retried) or ``timeout`` (504); Redis unreachable is retried with back-off. One run
of an item at a time: a run holds the item's lease (``workers.item_lease``). Each outcome and
why: docs/methods/service.md § The tasks.
"""
from __future__ import annotations

import json
import logging
from typing import Any, Callable

import numpy as np
import redis as redis_lib
from billiard.exceptions import SoftTimeLimitExceeded, TimeLimitExceeded
from celery import Task

from graspdb.settings import HARD_LIMIT_GRACE, get_settings
from models_store.errors import InputError, StoreError
from workers.affordance.artifacts import load_affordance_model
from workers.affordance.service import predict_affordance
from workers.broker import TASK_NAME
from workers.celery_app import app, enqueue, redis_client
from workers.classify.retrieval import retrieve_cloud
from workers.classify.service import classify_cloud, load_classifier
from workers.fusion.model import load_fusion_model
from workers.fusion.planner import plan_cloud
from workers.item_lease import ItemLease, lease_key
from workers.jobstore import JobStore, failure_json
from workers.payloads import unpack_loaded
from workers.prototypes.artifacts import load_prototype_model
from workers.prototypes.service import fit_cloud
from workers.resources import Resources, get_resources
from workers.shared.scene import describe_segmentation

log = logging.getLogger("graspdb.worker")

Handler = Callable[[Resources, dict], dict]
TRANSIENT = (redis_lib.ConnectionError, redis_lib.TimeoutError)
HANDLERS: dict[str, Handler] = {}


def kind(name: str) -> Callable[[Handler], Handler]:
    """Register the handler of job item kind ``name``."""

    def register(fn: Handler) -> Handler:
        HANDLERS[name] = fn
        return fn

    return register


def to_jsonable(value: Any) -> Any:
    """numpy arrays and scalars to lists and Python numbers, recursively."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    return value


def input_error(exc: InputError) -> str:
    """The stored result of an item whose request was refused."""
    return failure_json({"type": "input_error", "field": exc.field, "message": exc.message})


def store_error(exc: StoreError) -> str:
    """The stored result of an item the store cannot serve (an operator's fix)."""
    return failure_json({"type": "store_error", "message": str(exc)})


def timeout_error(limit: float, killed: bool = False) -> str:
    """The stored result of an item that ran past its time limit."""
    how = "its process was killed after not stopping" if killed else "it was stopped"
    return failure_json({"type": "timeout", "limit_s": limit,
                         "message": f"the item ran past its time limit of {limit:g} s and {how}; "
                                    "ask for less work (fewer candidates, points, exemplars) or raise "
                                    "GRASPDB_ITEM_TIME_LIMIT(S)"})


def run_handler(kind_name: str, resources: Resources, request: dict) -> str:
    """The item's result document as the JSON it is stored as (never raises for input or
    algorithm errors). An answer with NaN or infinity is refused here, by the one
    serialisation it gets, as an internal error."""
    try:
        return json.dumps(to_jsonable(HANDLERS[kind_name](resources, request)), allow_nan=False)
    except InputError as exc:
        return input_error(exc)
    except StoreError as exc:  # the store lacks what this kind needs: an operator's fix
        log.error("%s item: %s", kind_name, exc)
        return store_error(exc)
    except (*TRANSIENT, SoftTimeLimitExceeded):  # retried / recorded as a timeout by run_item
        raise
    except Exception as exc:  # a bug: record it so the job finishes, keep the traceback in the log
        log.exception("%s item failed", kind_name)
        return failure_json({"type": "internal_error", "message": f"{type(exc).__name__}: {exc}"})


_jobs: JobStore | None = None


def job_store() -> JobStore:
    global _jobs
    if _jobs is None:
        settings = get_settings()
        _jobs = JobStore(redis_client(settings), settings.job_expiry)
    return _jobs


class ItemTask(Task):
    """The item task's class: records a hard time limit, which kills the pool process."""

    def on_failure(self, exc, task_id, args, kwargs, einfo) -> None:
        # Runs in the worker's main process (the pool process is gone), so the lease it held
        # is released here: the item is finished.
        if isinstance(exc, TimeLimitExceeded) and len(args) == 2:
            job_id, index = args
            jobs = job_store()
            soft = float(exc.args[0]) - HARD_LIMIT_GRACE if exc.args else get_settings().item_time_limit
            jobs.put_result(job_id, index, timeout_error(soft, killed=True))
            jobs.redis.delete(lease_key(job_id, index))


@app.task(
    name=TASK_NAME,
    base=ItemTask,
    bind=True,
    autoretry_for=TRANSIENT,
    retry_backoff=1,
    retry_backoff_max=30,
    retry_jitter=True,
    max_retries=get_settings().task_max_retries,
)
def run_item(self, job_id: str, index: int) -> None:
    """Run item ``index`` of job ``job_id`` unless it is done, cancelled, expired or running
    elsewhere (then it is re-enqueued for when that run's lease would lapse)."""
    jobs = job_store()
    lease = ItemLease(jobs.redis, job_id, index)
    record, has_result, packed, leased, held_for, arrays = jobs.start_item(job_id, index, lease)  # one round trip
    if record is None or record.cancelled or has_result or packed is None:
        return
    if not leased:
        wait = held_for + 0.5
        log.info("job %s item %d: running elsewhere; re-enqueued for %.1fs from now", job_id, index, wait)
        enqueue(app, get_settings(), job_id, record.kinds, [index], countdown=wait)
        return
    with lease:
        soft = (self.request.timelimit or (None, None))[1]
        try:
            request = unpack_loaded(packed, arrays)
            result = run_handler(record.kinds[index], get_resources(get_settings()), request)
        except InputError as exc:  # an uploaded cloud it names expired
            result = input_error(exc)
        except StoreError as exc:  # the worker started before the store was built, and it still is not
            result = store_error(exc)
        except SoftTimeLimitExceeded:
            log.warning("job %s item %d (%s): past its time limit of %s s", job_id, index, record.kinds[index], soft)
            result = timeout_error(float(soft) if soft else get_settings().time_limits(record.kinds[index])[0])
        if not jobs.put_result(job_id, index, result, lease):
            log.info("job %s item %d: already recorded (re-delivered), kept the first", job_id, index)


# -- kinds ---------------------------------------------------------------------------------


@kind("affordance")
def affordance(resources: Resources, request: dict) -> dict:
    """``POST /v1/affordance``: [Veres20] affordance from an exploration history."""

    model = resources.model("affordance", lambda store: load_affordance_model(store.path))
    answer = predict_affordance(model, request["object_points"], request["history"], request["query_points"])
    return {**answer, "frame_id": request["frame_id"]}


@kind("classify")
def classify(resources: Resources, request: dict) -> dict:
    """``POST /v1/grasps/classify``: [Bohg16] template classification of a scene."""

    model = resources.model("forests", load_classifier)
    return classify_cloud(model, request["points"], request["viewpoint"], top_k=request["top_k"],
                          max_candidates=request["max_candidates"], grasps=request["grasps"],
                          frame_id=request["frame_id"])


@kind("plan")
def plan(resources: Resources, request: dict) -> dict:
    """``POST /v1/grasps/plan``: [Brook11] collaborative grasp planning."""

    model = resources.model("fusion", load_fusion_model)
    return plan_cloud(model, request["points"], request["viewpoint"], representations=request["representations"],
                      naive=request["naive"], exclude_objects=request["exclude_objects"],
                      history=request["history"], top_k=request["top_k"], frame_id=request["frame_id"])


@kind("prototypes")
def prototypes(resources: Resources, request: dict) -> dict:
    """``POST /v1/prototypes/fit``: [Detry13] prototype fit to a snapshot."""

    model = resources.model("prototypes", load_prototype_model)
    return fit_cloud(model, request["points"], request["viewpoint"], top_k=request["top_k"],
                     workspace=request["workspace"], approach_cone=request["approach_cone"], seed=request["seed"],
                     frame_id=request["frame_id"])


@kind("retrieve")
def retrieve(resources: Resources, request: dict) -> dict:
    """``POST /v1/shapes/retrieve``: [Bohg16] shape retrieval for grasps of a scene."""

    model = resources.model("forests", load_classifier)
    return retrieve_cloud(model, request["points"], request["viewpoint"], grasps=request["grasps"],
                          positive_only=request["positive_only"], sample_points=request["sample_points"],
                          max_exemplars=request["max_exemplars"], max_candidates=request["max_candidates"],
                          frame_id=request["frame_id"])


@kind("segment")
def segment(resources: Resources, request: dict) -> dict:
    """``POST /v1/scenes/segment``: the table plane and object clusters classify samples from."""

    return {**describe_segmentation(request["points"], request["viewpoint"]), "frame_id": request["frame_id"]}
