"""graspdb.client against the live service (uvicorn → Redis → Celery worker)."""
from __future__ import annotations

import pytest

from graspdb.client import Client, ServiceError, ServiceUnreachable
from graspdb.embedded_redis import free_port
from tests.integration.test_service import CENTRE, POINTS

pytestmark = pytest.mark.integration

HISTORY = [{"position": CENTRE, "force": [0.0, 0.0, -2.0], "torque": [0.0, 0.0, 0.0], "success": True}]


@pytest.fixture
def gdb(api):
    with Client(api.url) as client:
        yield client


def test_affordance_inline_and_via_a_followed_202_agree(gdb):
    inline = gdb.affordance(POINTS, HISTORY, query_points=POINTS[:3], frame_id="tray_link", wait=30)
    followed = gdb.affordance(POINTS, HISTORY, query_points=POINTS[:3], frame_id="tray_link", wait=0)
    assert inline == followed
    assert inline["frame_id"] == "tray_link" and len(inline["probabilities"]) == 3


def test_batch_results_in_order(gdb):
    items = [{"kind": "affordance", "request": gdb.affordance_request(POINTS, HISTORY, POINTS[:n])} for n in (1, 2, 3)]
    results = gdb.results(items, timeout=120, progress=False)
    assert [len(r["probabilities"]) for r in results] == [1, 2, 3]
    assert gdb.jobs(limit=1)["items"][0]["progress"] == {"done": 3, "total": 3}


def test_errors_are_readable(gdb):
    with pytest.raises(ServiceError) as bad:
        gdb.call("/v1/affordance", {"object": {"points_b64": "@@@"}})
    assert bad.value.status == 422
    assert str(bad.value).startswith("422 POST /v1/affordance: body.object.points_b64: malformed base64")
    far = [{**HISTORY[0], "force": [0.0, 0.0, -5000.0]}]
    with pytest.raises(ServiceError) as refused:  # refused by the worker, after a followed 202
        gdb.affordance(POINTS, far, wait=0)
    assert refused.value.status == 422 and "history" in str(refused.value)
    with pytest.raises(ServiceError, match="404 GET /v1/jobs/"):
        gdb.job("0" * 32)


def test_nothing_listening_is_service_unreachable():
    with Client(f"http://127.0.0.1:{free_port()}") as client, pytest.raises(ServiceUnreachable, match="healthz"):
        client.health()


def test_classify_and_retrieve_through_the_client(gdb):
    from tests.scenes import box_view

    points, eye = box_view(pixels=60)
    ranked = gdb.classify(points, eye, frame_id="table", top_k=3, max_candidates=10, wait=60)
    assert ranked["frame_id"] == "table" and len(ranked["grasps"]) == 3
    scores = [g["score"] for g in ranked["grasps"]]
    assert scores == sorted(scores, reverse=True)
    top = ranked["grasps"][0]["pose"]
    shapes = gdb.retrieve(points, eye, grasps=[top], frame_id="table", max_exemplars=3, wait=60)
    assert len(shapes["results"]) == 1 and len(shapes["results"][0]["exemplars"]) <= 3


def test_binary_and_json_bodies_give_the_same_answer(api):
    with Client(api.url) as binary, Client(api.url, binary=False) as as_json:
        one = binary.affordance(POINTS, HISTORY, query_points=POINTS[:3], frame_id="tray_link", wait=30)
        other = as_json.affordance(POINTS, HISTORY, query_points=POINTS[:3], frame_id="tray_link", wait=30)
        assert one == other
        cloud_id = binary.upload_points(POINTS)
        assert binary.affordance(cloud_id, HISTORY, query_points=POINTS[:3], frame_id="tray_link", wait=30) == one


def test_the_cli_asks_a_server_with_the_binary_body_and_prints_its_json_answer(api, tmp_path, capsys):
    import json

    import numpy as np

    from graspdb.cli import main
    from tests.scenes import box_view

    points, eye = box_view()
    np.save(tmp_path / "box.npy", points)
    assert main(["classify", str(tmp_path / "box.npy"), "--viewpoint", ",".join(map(repr, eye.tolist())), "--top-k", "3",
                 "--max-candidates", "10", "--server", api.url, "--json"]) == 0
    with Client(api.url, binary=False) as as_json:
        assert json.loads(capsys.readouterr().out) == as_json.classify(points, eye, top_k=3, max_candidates=10, wait=30)
