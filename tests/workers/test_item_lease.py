"""The per-item lease: one holder at a time, renewed while held, lapsing when its holder dies."""
from __future__ import annotations

import time
import uuid

from workers.item_lease import ItemLease, lease_key


def test_second_run_cannot_take_a_held_lease_and_learns_when_it_lapses(client):
    job_id = uuid.uuid4().hex
    first, second = ItemLease(client, job_id, 0, ttl=5), ItemLease(client, job_id, 0, ttl=5)
    assert first.acquire() and not second.acquire()
    assert 4000 < client.pttl(lease_key(job_id, 0)) <= 5000
    assert ItemLease(client, job_id, 1, ttl=5).acquire()  # another item of the job is free


def test_lease_is_renewed_while_held_and_released_after(client):
    job_id = uuid.uuid4().hex
    lease = ItemLease(client, job_id, 0, ttl=0.6)
    assert lease.acquire()
    with lease:
        time.sleep(1.5)  # 2.5 TTLs: only the renewals keep it
        assert not ItemLease(client, job_id, 0).acquire()
    assert not client.exists(lease_key(job_id, 0))


def test_a_dead_holders_lease_lapses_and_is_not_released_by_another(client):
    job_id = uuid.uuid4().hex
    dead = ItemLease(client, job_id, 0, ttl=0.5)
    assert dead.acquire()  # never renewed: its process "died"
    other = ItemLease(client, job_id, 0, ttl=0.5)
    other.__exit__(None, None, None)  # releasing what it does not hold deletes nothing
    assert client.exists(lease_key(job_id, 0))
    time.sleep(0.6)
    assert other.acquire()
