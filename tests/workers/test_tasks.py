"""The generic task: runs an item once, records every outcome, skips cancelled and finished work."""
from __future__ import annotations

import json
import uuid

import numpy as np
import pytest
import redis

import workers.resources
import workers.tasks as tasks
from graspdb.embedded_redis import EmbeddedRedis
from models_store.errors import InputError, StoreError
from models_store.store import Store
from tests.scenes import box_view
from workers.jobstore import JobStore
from workers.resources import Resources


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    with EmbeddedRedis(tmp_path_factory.mktemp("redis"), fsync="everysec") as server:
        client = redis.Redis.from_url(server.url)
        yield JobStore(client, expiry=60)
        client.close()


@pytest.fixture
def calls(jobs, tiny_store, monkeypatch):
    """Test kinds registered in the real handler table; the task uses the test Redis and store."""
    seen: list[dict] = []

    def echo(resources, request):
        seen.append(request)
        return {"sum": np.asarray(request["points"]).sum(axis=0), "n": np.int64(len(request["points"]))}

    def refuse(resources, request):
        raise InputError("history[0].force", "5 kN is not a wrist reading")

    def no_model(resources, request):
        raise StoreError("store has no forest")

    def bug(resources, request):
        raise ZeroDivisionError("division by zero")

    def missing_file(resources, request):
        raise FileNotFoundError("forest.skops")

    def nan(resources, request):
        return {"p": float("nan")}

    for name, fn in [("echo", echo), ("refuse", refuse), ("no_model", no_model), ("bug", bug), ("nan", nan),
                     ("missing_file", missing_file)]:
        monkeypatch.setitem(tasks.HANDLERS, name, fn)
    monkeypatch.setattr(tasks, "_jobs", jobs)
    monkeypatch.setattr(workers.resources, "_resources", Resources(Store.open(tiny_store)))
    return seen


def job(jobs: JobStore, kinds: list[str]) -> str:
    job_id = uuid.uuid4().hex
    jobs.create(job_id, kinds, [{"points": np.array([[1.0, 2.0, 3.0], [1.0, 0.0, 0.0]])} for _ in kinds])
    return job_id


def test_item_runs_once_and_its_answer_is_json(jobs, calls):
    job_id = job(jobs, ["echo"])
    tasks.run_item(job_id, 0)
    tasks.run_item(job_id, 0)  # re-delivered: already recorded, not run again
    assert len(calls) == 1
    record = jobs.get(job_id, with_results=True)
    assert record.state == "done" and record.results == [{"sum": [2.0, 2.0, 3.0], "n": 2}]


def test_cancelled_job_items_are_skipped(jobs, calls):
    job_id = job(jobs, ["echo", "echo"])
    jobs.cancel(job_id)
    tasks.run_item(job_id, 0)
    assert calls == [] and jobs.get(job_id, with_results=True).results == [None, None]


def test_expired_job_is_a_no_op(jobs, calls):
    tasks.run_item(uuid.uuid4().hex, 0)
    assert calls == []


@pytest.mark.parametrize(
    "kind, error",
    [
        ("refuse", {"type": "input_error", "field": "history[0].force", "message": "5 kN is not a wrist reading"}),
        ("no_model", {"type": "store_error", "message": "store has no forest"}),
        ("bug", {"type": "internal_error", "message": "ZeroDivisionError: division by zero"}),
        # an OSError of the handler is recorded (not retried as if Redis were down, forever)
        ("missing_file", {"type": "internal_error", "message": "FileNotFoundError: forest.skops"}),
    ],
)
def test_failures_are_recorded_as_error_results(jobs, calls, kind, error):
    job_id = job(jobs, [kind])
    tasks.run_item(job_id, 0)
    assert jobs.get(job_id, with_results=True).results == [{"error": error}]


def test_a_non_finite_answer_is_an_internal_error_not_invalid_json(jobs, calls):
    job_id = job(jobs, ["nan"])
    tasks.run_item(job_id, 0)
    result = jobs.get(job_id, with_results=True).results[0]
    assert result["error"]["type"] == "internal_error"
    json.dumps(result, allow_nan=False)


def test_celery_is_configured_for_at_least_once_delivery():
    assert tasks.app.conf.task_serializer == "json" and tasks.app.conf.accept_content == ["json"]
    assert tasks.app.conf.task_acks_late and tasks.app.conf.task_reject_on_worker_lost
    assert tasks.app.conf.worker_prefetch_multiplier == 1
    assert tasks.run_item.max_retries >= 1 and tasks.run_item.retry_backoff


def test_an_item_past_its_soft_time_limit_ends_as_a_timeout(jobs, calls, monkeypatch):
    from billiard.exceptions import SoftTimeLimitExceeded

    def slow(resources, request):
        raise SoftTimeLimitExceeded()  # what billiard raises in the handler at the soft limit

    monkeypatch.setitem(tasks.HANDLERS, "slow", slow)
    job_id = job(jobs, ["slow", "echo"])
    tasks.run_item(job_id, 0)
    tasks.run_item(job_id, 1)
    record = jobs.get(job_id, with_results=True)
    assert record.state == "done"
    error = record.results[0]["error"]
    assert error["type"] == "timeout" and error["limit_s"] == 120.0 and "time limit of 120 s" in error["message"]
    assert record.results[1] == {"sum": [2.0, 2.0, 3.0], "n": 2}


def test_a_hard_time_limit_is_recorded_by_the_main_process(jobs, calls):
    from billiard.exceptions import TimeLimitExceeded

    from workers.item_lease import ItemLease, lease_key

    job_id = job(jobs, ["echo"])
    assert ItemLease(jobs.redis, job_id, 0).acquire()  # held by the pool process that was killed
    tasks.run_item.on_failure(TimeLimitExceeded(130.0), "task-id", (job_id, 0), {}, None)
    record = jobs.get(job_id, with_results=True)
    assert record.state == "done" and record.results[0]["error"]["type"] == "timeout"
    assert record.results[0]["error"]["limit_s"] == 120.0 and not jobs.redis.exists(lease_key(job_id, 0))


def test_an_item_running_elsewhere_is_re_enqueued_not_run(jobs, calls, monkeypatch):
    from workers.item_lease import ItemLease

    sent = []
    monkeypatch.setattr(tasks, "enqueue", lambda app, settings, job_id, kinds, indices, countdown: sent.append(
        (job_id, list(indices), countdown)))
    job_id = job(jobs, ["echo"])
    holder = ItemLease(jobs.redis, job_id, 0, ttl=5)
    assert holder.acquire()
    tasks.run_item(job_id, 0)
    assert calls == [] and sent[0][:2] == (job_id, [0]) and 4.5 < sent[0][2] <= 5.5
    holder.__exit__(None, None, None)
    tasks.run_item(job_id, 0)
    assert len(calls) == 1 and jobs.get(job_id).state == "done"

def test_segment_handler_answers_labels_per_point_and_echoes_the_frame():
    points, eye = box_view(size=0.06)
    answer = json.loads(tasks.run_handler("segment", None, {"points": points, "viewpoint": eye, "frame_id": "table"}))
    assert answer["frame_id"] == "table" and len(answer["labels"]) == len(points)
    assert set(answer["labels"]) <= {-1, 0, 1} and len(answer["clusters"]) == 1
