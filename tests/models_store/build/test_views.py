"""The fusion stage's per-view work: views dealt round-robin, results independent of the dealing."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models_store.build.fusion import prototype_view
from models_store.build.views import ViewJob, map_views, stored_views
from models_store.store import Store


def test_stored_views_go_round_robin_over_the_objects(tiny_store):
    store = Store.open(tiny_store)
    objects = store.object_ids[:3]
    views = list(stored_views(store, objects, limit=5))
    assert [v[0] for v in views] == [objects[0], objects[1], objects[2], objects[0], objects[1]]
    object_id, points, viewpoint, T = views[0]
    offsets = np.asarray(store.object_array(object_id, "view_offsets"))
    assert points.shape == (offsets[1] - offsets[0], 3) and viewpoint.shape == (3,) and T.shape == (4, 4)


@pytest.mark.slow(seconds=15)
def test_two_processes_give_what_one_gives_view_for_view(tiny_store):
    store = Store.open(tiny_store)
    validation = [o["id"] for o in store.manifest["objects"] if o["split"] == "validation"]
    views = list(stored_views(store, validation, limit=2))
    job = ViewJob(str(tiny_store), json.dumps(store.manifest, sort_keys=True), 0)
    one = map_views(prototype_view, job, views, "", False, n_jobs=1)
    two = map_views(prototype_view, job, views, "", False, n_jobs=2)
    assert len(one) == len(two) == 2 and all(r is not None for r in one)
    for a, b in zip(one, two):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a[0], b[0])  # fit scores
            np.testing.assert_array_equal(a[1], b[1])  # labelled successes
