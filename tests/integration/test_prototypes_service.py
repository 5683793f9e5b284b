"""Over HTTP (uvicorn → Redis → Celery worker): the prototype fit answers as the function does."""
from __future__ import annotations

import numpy as np
import pytest

from api.clouds import encode_b64_points
from models_store.store import Store
from tests.integration.servers import wait_job
from tests.scenes import box_view
from workers.prototypes.artifacts import load_prototype_model
from workers.prototypes.service import fit_cloud

pytestmark = pytest.mark.integration

POINTS, EYE = box_view(pixels=120)
CLOUD = {"points_b64": encode_b64_points(POINTS), "viewpoint": EYE.tolist(), "frame_id": "table"}


def as_sent(points: np.ndarray) -> np.ndarray:
    return points.astype(np.float32).astype(np.float64)


def test_fit_over_http_is_the_fit_function(http, tiny_store):
    response = http.post("/v1/prototypes/fit", json={"cloud": CLOUD, "top_k": 2, "seed": 1}, params={"wait": 60})
    assert response.status_code == 200, response.text
    model = load_prototype_model(Store.open(tiny_store))
    assert response.json() == fit_cloud(model, as_sent(POINTS), EYE, top_k=2, seed=1, frame_id="table")


def test_a_fit_inside_a_batch_job_is_done_by_the_worker(http):
    item = {"kind": "prototypes", "request": {"cloud": CLOUD, "top_k": 1}}
    response = http.post("/v1/jobs", json={"items": [item]})
    assert response.status_code == 202, response.text
    job = wait_job(http, response.json()["id"], timeout=120)
    result = job["results"][0]
    assert len(result["fits"]) == 1 and result["frame_id"] == "table"


def test_a_workspace_excluding_everything_is_422_on_workspace_from_the_worker(http):
    body = {"cloud": CLOUD, "workspace": {"min": [1, 1, 1], "max": [2, 2, 2]}}
    response = http.post("/v1/prototypes/fit", json=body, params={"wait": 60})
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == ["body", "workspace"]


def test_approach_only_from_below_with_a_low_workspace_gives_no_fits_and_a_reason(http):
    body = {"cloud": CLOUD, "approach_cone": {"axis": [0, 0, 1], "max_angle_deg": 5},
            "workspace": {"min": [-1, -1, 0], "max": [1, 1, 0.07]}}
    response = http.post("/v1/prototypes/fit", json=body, params={"wait": 60})
    assert response.status_code == 200, response.text
    assert response.json()["fits"] == [] and response.json()["reason"]
