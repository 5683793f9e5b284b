"""POST /v1/scenes/segment: a scene cloud is queued as a segment job; a cloud without a viewpoint is a 422."""
from __future__ import annotations

from tests.api.test_classify import CLOUD, locs


def test_valid_request_without_worker_is_202_of_kind_segment(client):
    response = client.post("/v1/scenes/segment", json={"cloud": CLOUD}, params={"wait": 0})
    assert response.status_code == 202, response.text
    assert client.get(response.headers["location"]).json()["kinds"] == ["segment"]


def test_viewpoint_is_required_and_named(client):
    response = client.post("/v1/scenes/segment", json={"cloud": {"points_b64": CLOUD["points_b64"]}})
    assert response.status_code == 422
    assert locs(response) == [["body", "cloud", "viewpoint"]]
