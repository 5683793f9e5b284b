"""Job records in a real Redis: exactly-once results, completion, idempotency, the stalled sweep."""
from __future__ import annotations

import json
import threading
import time
import uuid

import numpy as np
import pytest
import redis

from graspdb.embedded_redis import EmbeddedRedis
from workers.item_lease import ItemLease, lease_key
from workers.jobstore import (
    ACTIVE,
    QUEUE_DEPTH,
    IdempotencyConflict,
    JobStore,
    QueueFull,
    events_channel,
    is_error_result,
    job_key,
    results_key,
)
from workers.payloads import unpack_loaded


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with EmbeddedRedis(tmp_path_factory.mktemp("redis"), fsync="everysec") as s:
        yield s


@pytest.fixture
def client(server):
    c = redis.Redis.from_url(server.url)
    yield c
    c.close()


@pytest.fixture
def jobs(client):
    return JobStore(client, expiry=60)


def new_job(jobs: JobStore, n: int = 3, kinds: list[str] | None = None) -> str:
    job_id = uuid.uuid4().hex
    jobs.create(job_id, kinds or ["affordance"] * n, [{"i": i, "points": np.full((2, 3), i, np.float32)} for i in range(n)])
    return job_id


def test_created_job_is_queued_with_its_items_readable(jobs):
    job_id = new_job(jobs, 2)
    record = jobs.get(job_id, with_results=True)
    assert (record.state, record.total, record.done, record.results) == ("queued", 2, 0, [None, None])
    started, has_result, packed = jobs.start_item(job_id, 1)[:3]
    assert started.state == "running" and started.started_at is not None and not has_result and packed
    item = jobs.load_item(job_id, 1)
    assert item["i"] == 1
    np.testing.assert_array_equal(item["points"], np.ones((2, 3), np.float32))
    assert item["points"].dtype == np.float32


def test_a_redelivered_result_is_recorded_once(jobs):
    job_id = new_job(jobs, 2)
    first_start = jobs.start_item(job_id, 0)[0].started_at
    assert jobs.put_result(job_id, 0, json.dumps({"answer": "first"}))
    record, has_result = jobs.start_item(job_id, 0)[:2]  # the re-delivery sees the result, keeps the first stamp
    assert has_result and record.started_at == first_start
    assert not jobs.put_result(job_id, 0, json.dumps({"answer": "second"}))
    record = jobs.get(job_id, with_results=True)
    assert record.done == 1 and record.state == "running"
    assert record.results == [{"answer": "first"}, None]


def test_start_item_takes_the_lease_only_for_an_item_that_is_to_run(jobs):
    job_id = new_job(jobs, 3)
    first, second = ItemLease(jobs.redis, job_id, 0, ttl=5), ItemLease(jobs.redis, job_id, 0, ttl=5)
    started = jobs.start_item(job_id, 0, first)
    assert started.leased  # and with it the request's arrays, in the same round trip
    np.testing.assert_array_equal(unpack_loaded(started.request, started.arrays)["points"], np.zeros((2, 3)))
    taken = jobs.start_item(job_id, 0, second)  # a second delivery while the first runs
    assert not taken.leased and not taken.arrays and 4.0 < taken.lease_remaining <= 5.0
    assert jobs.redis.get(lease_key(job_id, 0)) == first.token.encode()
    assert jobs.put_result(job_id, 1, json.dumps({"done": True}))
    done = jobs.start_item(job_id, 1, ItemLease(jobs.redis, job_id, 1))  # already answered
    assert done.has_result and not done.leased and not jobs.redis.exists(lease_key(job_id, 1))
    jobs.cancel(job_id)
    cancelled = jobs.start_item(job_id, 2, ItemLease(jobs.redis, job_id, 2))
    assert cancelled.record.cancelled and not cancelled.leased and not jobs.redis.exists(lease_key(job_id, 2))
    gone = jobs.start_item(uuid.uuid4().hex, 0, ItemLease(jobs.redis, job_id, 0))
    assert gone.record is None and not gone.leased


def test_last_result_finishes_the_job_and_wakes_waiters(jobs, client):
    job_id = new_job(jobs, 2)
    pubsub = client.pubsub(ignore_subscribe_messages=True)
    pubsub.subscribe(events_channel(job_id))
    jobs.put_result(job_id, 1, "{}")
    assert client.sismember(ACTIVE, job_id) and jobs.get(job_id).finished_at is None
    jobs.put_result(job_id, 0, "{}")
    record = jobs.get(job_id)
    assert record.state == "done" and record.finished_at is not None
    assert not client.sismember(ACTIVE, job_id)
    deadline = time.monotonic() + 2
    message = None
    while message is None and time.monotonic() < deadline:
        message = pubsub.get_message(timeout=0.2)
    assert message["data"] == b"done"
    pubsub.close()


def test_writes_after_expiry_do_not_resurrect_the_job(jobs, client):
    job_id = new_job(jobs, 1)
    client.delete(job_key(job_id))  # what expiry does
    assert not jobs.put_result(job_id, 0, "{}")
    assert jobs.start_item(job_id, 0)[0] is None
    assert jobs.cancel(job_id) is None
    assert not client.exists(job_key(job_id)) and not client.exists(results_key(job_id))
    assert jobs.get(job_id) is None


def test_cancel_marks_and_leaves_the_active_set(jobs, client):
    job_id = new_job(jobs, 2)
    record = jobs.cancel(job_id)
    assert record.state == "cancelled" and not client.sismember(ACTIVE, job_id)


def test_every_key_of_a_job_expires(jobs, client):
    job_id = new_job(jobs, 1)
    jobs.put_result(job_id, 0, "{}")
    for key in (job_key(job_id), f"graspdb:job:{job_id}:items", results_key(job_id)):
        assert 0 < client.ttl(key) <= 60
    array_ref = json.loads(client.hget(f"graspdb:job:{job_id}:items", 0))["points"]["$array"]
    assert 0 < client.ttl(f"graspdb:array:{array_ref}") <= 60


def test_idempotency_key_same_body_same_id_other_body_conflicts(jobs):
    key = uuid.uuid4().hex
    job_id, new = jobs.reserve_idempotency(key, "digest-a")
    again, again_new = jobs.reserve_idempotency(key, "digest-a")
    assert new and not again_new and again == job_id
    with pytest.raises(IdempotencyConflict):
        jobs.reserve_idempotency(key, "digest-b")


def test_create_if_absent_writes_once(jobs):
    job_id = uuid.uuid4().hex
    assert jobs.create(job_id, ["a"], [{"v": 1}], if_absent=True)
    assert not jobs.create(job_id, ["a", "b"], [{"v": 2}, {"v": 3}], if_absent=True)
    assert jobs.get(job_id).total == 1 and jobs.load_item(job_id, 0) == {"v": 1}


def test_concurrent_requests_with_one_key_make_one_job(jobs, client):
    key, created, ids = uuid.uuid4().hex, [], []
    lock = threading.Lock()
    start = threading.Barrier(8)

    def request():
        start.wait()
        job_id, _ = jobs.reserve_idempotency(key, "same-body")
        made = jobs.create(job_id, ["a"], [{"v": 1}], if_absent=True)
        with lock:
            ids.append(job_id)
            created.append(made)

    threads = [threading.Thread(target=request) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(ids)) == 1 and created.count(True) == 1


def test_stalled_sweep_returns_missing_items_once_per_period(jobs):
    job_id = new_job(jobs, 3)
    jobs.put_result(job_id, 1, "{}")
    now = time.time() + 1000  # the job made no progress for 1000 s
    stalled = {j: (missing, kinds) for j, missing, kinds in jobs.stalled(now, after=100)}
    assert stalled[job_id] == ([0, 2], ["affordance"] * 3)
    assert job_id not in {j for j, _, _ in jobs.stalled(now + 50, after=100)}  # touched
    assert job_id in {j for j, _, _ in jobs.stalled(now + 150, after=100)}


def test_list_is_newest_first_and_pages(jobs):
    ids = [new_job(jobs, 1) for _ in range(3)]
    total, page = jobs.list(0, 2)
    assert [r.id for r in page] == ids[::-1][:2] and total >= 3


# -- admission control: the queue depth ------------------------------------------------------

@pytest.fixture
def empty_queue(client):
    """A Redis with no jobs, so the depth is this test's alone."""
    client.flushdb()
    return client


def test_depth_counts_items_until_their_results_are_written(jobs, empty_queue):
    job_id = new_job(jobs, 3)
    assert jobs.depth() == 3
    jobs.put_result(job_id, 0, "{}")
    jobs.put_result(job_id, 0, "{}")  # a re-delivery takes nothing more off
    assert jobs.depth() == 2
    jobs.put_result(job_id, 1, "{}")
    jobs.put_result(job_id, 2, "{}")
    assert jobs.depth() == 0


def test_cancel_takes_the_unfinished_items_off_once(jobs, empty_queue):
    job_id = new_job(jobs, 4)
    jobs.put_result(job_id, 0, "{}")
    jobs.cancel(job_id)
    jobs.cancel(job_id)
    assert jobs.depth() == 0
    jobs.put_result(job_id, 1, "{}")  # the item that was running when the cancel came
    assert jobs.depth() == 0


def test_a_job_past_the_limit_is_refused_with_nothing_written(jobs, empty_queue):
    new_job(jobs, 3)
    job_id = uuid.uuid4().hex
    with pytest.raises(QueueFull, match="3 of 4 queued"):
        jobs.create(job_id, ["affordance"] * 2, [{"i": 0}, {"i": 1}], max_queued=4)
    assert jobs.get(job_id) is None and jobs.depth() == 3
    assert not [k for k in empty_queue.keys("*") if job_id.encode() in k]
    assert not empty_queue.zscore("graspdb:jobs", job_id) and not empty_queue.sismember(ACTIVE, job_id)
    assert jobs.create(job_id, ["affordance"], [{"i": 0}], max_queued=4)  # one still fits
    assert jobs.depth() == 4


def test_concurrent_admissions_never_pass_the_limit(server, empty_queue):
    """Eight threads race 30 one-item jobs each into a queue of 50: exactly 50 get in."""
    admitted, refused = [], []

    def submit():
        store = JobStore(redis.Redis.from_url(server.url), expiry=60)
        for _ in range(30):
            job_id = uuid.uuid4().hex
            try:
                store.create(job_id, ["affordance"], [{"i": 0}], max_queued=50)
                admitted.append(job_id)
            except QueueFull:
                refused.append(job_id)

    threads = [threading.Thread(target=submit) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert (len(admitted), len(refused)) == (50, 190)
    assert int(empty_queue.get(QUEUE_DEPTH)) == 50 == empty_queue.scard(ACTIVE)


def test_reconcile_recomputes_the_depth_from_the_active_jobs(jobs, empty_queue, client):
    done_one = new_job(jobs, 3)
    jobs.put_result(done_one, 0, "{}")
    cancelled = new_job(jobs, 2)
    jobs.cancel(cancelled)
    expired = new_job(jobs, 5)
    client.delete(job_key(expired))  # expired unfinished: its items were still counted
    client.set(QUEUE_DEPTH, 99)
    assert jobs.reconcile_depth() == 2 == jobs.depth()


def test_prune_index_drops_only_expired_ids(client):
    short = JobStore(client, expiry=1)
    old, new = uuid.uuid4().hex, uuid.uuid4().hex
    client.zadd("graspdb:jobs", {old: time.time() - 5, new: time.time()})
    assert short.prune_index() >= 1
    assert client.zscore("graspdb:jobs", old) is None and client.zscore("graspdb:jobs", new) is not None


def test_a_jobs_task_messages_are_pushed_only_with_the_job(jobs, empty_queue):
    messages = [("test-queue", b'{"item": 0}'), ("test-queue", b'{"item": 1}')]
    job_id = uuid.uuid4().hex
    assert jobs.create(job_id, ["affordance"] * 2, [{"i": 0}, {"i": 1}], max_queued=10, messages=messages)
    assert empty_queue.lrange("test-queue", 0, -1) == [b'{"item": 1}', b'{"item": 0}']  # LPUSH: the first pops first
    assert jobs.get(job_id).total == 2
    assert not jobs.create(job_id, ["affordance"] * 2, [{}, {}], if_absent=True, messages=messages)
    with pytest.raises(QueueFull):
        jobs.create(uuid.uuid4().hex, ["affordance"] * 9, [{}] * 9, max_queued=10, messages=messages)
    assert empty_queue.llen("test-queue") == 2  # neither the existing job nor the refused one pushed


def test_a_failure_document_is_told_from_an_answer_by_its_first_bytes():
    assert is_error_result(json.dumps({"error": {"type": "timeout", "limit_s": 1.0}}).encode())
    assert not is_error_result(json.dumps({"grasps": [], "error_bars": [0.1]}).encode())
    assert not is_error_result(json.dumps({"grasps": [{"error": 0.0}]}).encode())
