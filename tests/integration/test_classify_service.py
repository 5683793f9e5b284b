"""Over HTTP (uvicorn → Redis → Celery worker): classify and retrieve answer as the functions do."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points
from models_store.store import Store
from tests.scenes import box_view
from workers.classify.retrieval import retrieve_cloud
from workers.classify.service import classify_cloud, load_classifier

pytestmark = pytest.mark.integration

POINTS, EYE = box_view()
CLOUD = {"points_b64": encode_b64_points(POINTS), "viewpoint": EYE.tolist(), "frame_id": "table"}


@pytest.fixture(scope="module")
def model(tiny_store):
    return load_classifier(Store.open(tiny_store))


def as_sent(points: np.ndarray) -> np.ndarray:
    """The cloud as the worker receives it (float32 on the wire)."""
    return points.astype(np.float32).astype(np.float64)


def test_classify_over_http_is_the_classify_function(http, model):
    response = http.post("/v1/grasps/classify", json={"cloud": CLOUD, "top_k": 5, "max_candidates": 20},
                         params={"wait": 60})
    assert response.status_code == 200, response.text
    direct = classify_cloud(model, as_sent(POINTS), EYE, top_k=5, max_candidates=20, frame_id="table")
    assert response.json() == direct


def test_retrieve_over_http_is_the_retrieve_function(http, model):
    body = {"cloud": CLOUD, "positive_only": True, "sample_points": 20, "max_exemplars": 5, "max_candidates": 20}
    response = http.post("/v1/shapes/retrieve", json=body, params={"wait": 60})
    assert response.status_code == 200, response.text
    direct = retrieve_cloud(model, as_sent(POINTS), EYE, positive_only=True, sample_points=20, max_exemplars=5,
                            max_candidates=20, frame_id="table")
    got = response.json()["results"][0]
    want = direct["results"][0]
    assert got["grasp"] == want["grasp"] and got["categories"] == want["categories"]
    assert [e["object_id"] for e in got["exemplars"]] == [e["object_id"] for e in want["exemplars"]]
    assert np.allclose(got["points"], want["points"])


def test_a_scene_without_objects_is_422_on_cloud_from_the_worker(http):
    flat = POINTS[POINTS[:, 2] < 1e-3]
    body = {"cloud": {"points_b64": encode_b64_points(flat), "viewpoint": EYE.tolist()}}
    response = http.post("/v1/grasps/classify", json=body, params={"wait": 60})
    assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    assert detail["loc"] == ["body", "cloud"] and "no object on the table" in detail["msg"]
