"""Over HTTP (uvicorn → Redis → Celery worker): the plan kind answers as plan_cloud does."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points
from models_store.store import Store
from tests.store_views import object_of, stored_view
from workers.fusion.model import load_fusion_model
from workers.fusion.planner import plan_cloud

pytestmark = pytest.mark.integration



@pytest.fixture(scope="module")
def mug(tiny_store):
    return object_of(Store.open(tiny_store), "mug")


@pytest.fixture(scope="module")
def view(tiny_store, mug):
    return stored_view(Store.open(tiny_store), mug, 1)


def test_plan_over_http_is_the_plan_function(http, tiny_store, view, mug):
    points, eye = view
    body = {"cloud": {"points_b64": encode_b64_points(points), "viewpoint": eye.tolist(), "frame_id": "table"},
            "exclude_objects": [mug], "top_k": 4}
    response = http.post("/v1/grasps/plan", json=body, params={"wait": 120})
    assert response.status_code == 200, response.text
    sent = points.astype(np.float32).astype(np.float64)
    direct = plan_cloud(load_fusion_model(Store.open(tiny_store)), sent, eye, exclude_objects=[mug], top_k=4,
                        frame_id="table")
    got = response.json()
    assert [g["score"] for g in got["grasps"]] == pytest.approx([g["score"] for g in direct["grasps"]])
    assert [h["object_id"] for h in got["hypotheses"]] == [h["object_id"] for h in direct["hypotheses"]]
    assert set(got["grasps"][0]["contributions"]) == {"cluster", "recognition", "classify"}


def test_a_cluster_too_small_is_422_on_cloud_from_the_worker(http, view):
    points, eye = view
    few = np.concatenate([points[points[:, 2] < 0.002], points[points[:, 2] > 0.02][:40]])
    body = {"cloud": {"points_b64": encode_b64_points(few), "viewpoint": eye.tolist()}}
    response = http.post("/v1/grasps/plan", json=body, params={"wait": 120})
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == ["body", "cloud"]
