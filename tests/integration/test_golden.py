"""Golden answers: every endpoint's answer on one fixed tiny-store scene, pinned to a file.

A refactor that moves code must leave every answer as it was: this test posts the same
requests over HTTP (uvicorn → Redis → Celery worker → the tiny store) and compares each answer
with ``tests/integration/golden/<name>.json`` to 1e-6 (relative) — the numba kernels run in
parallel, so the last bits of a float may differ between runs, never more. An answer that
changes on purpose (a new store revision, a method change) is re-pinned with
``GRASPDB_GOLDEN_UPDATE=1 pytest tests/integration/test_golden.py``; the diff of the JSON is
then the change's review.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import pytest

from graspdb.wire import encode_b64_points
from models_store.store import Store
from tests.store_views import object_of, stored_view

pytestmark = pytest.mark.integration

GOLDEN = Path(__file__).with_name("golden")
UPDATE = os.environ.get("GRASPDB_GOLDEN_UPDATE") == "1"
REL = 1e-6
ABS = 1e-9


def _close(got, want, where: str) -> list[str]:
    """Where ``got`` differs from ``want`` (same structure, floats to REL / ABS)."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            return [f"{where}: keys {sorted(got) if isinstance(got, dict) else type(got).__name__} != {sorted(want)}"]
        return [d for k in want for d in _close(got[k], want[k], f"{where}.{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{where}: length {len(got) if isinstance(got, list) else type(got).__name__} != {len(want)}"]
        return [d for i, (g, w) in enumerate(zip(got, want)) for d in _close(g, w, f"{where}[{i}]")]
    if isinstance(want, float) or isinstance(got, float):
        ok = isinstance(got, (int, float)) and math.isclose(got, want, rel_tol=REL, abs_tol=ABS)
        return [] if ok else [f"{where}: {got!r} != {want!r}"]
    return [] if got == want else [f"{where}: {got!r} != {want!r}"]


def check(name: str, answer) -> None:
    """Compare ``answer`` with the pinned file ``name`` (or write it with GRASPDB_GOLDEN_UPDATE=1)."""
    path = GOLDEN / f"{name}.json"
    if UPDATE:
        GOLDEN.mkdir(exist_ok=True)
        path.write_text(json.dumps(answer, indent=1, sort_keys=True) + "\n")
        return
    assert path.exists(), f"{path} missing: pin it with GRASPDB_GOLDEN_UPDATE=1"
    differences = _close(answer, json.loads(path.read_text()), name)
    assert not differences, "\n".join(differences[:20])


@pytest.fixture(scope="module")
def scene(tiny_store) -> dict:
    """A stored view of the tiny store's mug (its viewpoint) as a cloud body."""
    store = Store.open(tiny_store)
    points, eye = stored_view(store, object_of(store, "mug"), 1)
    return {"points_b64": encode_b64_points(points), "viewpoint": eye.tolist(), "frame_id": "table"}


def answer(http, path: str, body: dict) -> dict:
    response = http.post(path, json=body, params={"wait": 120})
    assert response.status_code == 200, response.text
    return response.json()


def test_store_endpoints_answer_as_pinned(http, tiny_store):
    objects = http.get("/v1/store/objects", params={"limit": 100}).json()
    first = objects["items"][0]["id"]
    mesh = http.get(f"/v1/store/objects/{first}/mesh")
    assert mesh.status_code == 200
    summary = http.get("/v1/store").json()
    summary.pop("path")  # where this machine keeps the store
    check("store", {"summary": summary, "objects": objects,
                    "object": http.get(f"/v1/store/objects/{first}").json(),
                    "mesh_sha256": hashlib.sha256(mesh.content).hexdigest(),
                    "views": http.get("/v1/store/views", params={"limit": 2}).json(),
                    "prototypes": http.get("/v1/prototypes").json()})


def test_segment_answers_as_pinned(http, scene):
    check("segment", answer(http, "/v1/scenes/segment", {"cloud": scene}))


def test_classify_answers_as_pinned(http, scene):
    check("classify", answer(http, "/v1/grasps/classify", {"cloud": scene, "top_k": 5}))


def test_retrieve_answers_as_pinned(http, scene):
    check("retrieve", answer(http, "/v1/shapes/retrieve", {"cloud": scene, "max_exemplars": 20, "sample_points": 50}))


def test_prototypes_answer_as_pinned(http, scene):
    check("prototypes", answer(http, "/v1/prototypes/fit", {"cloud": scene, "top_k": 3}))


def test_plan_answers_as_pinned(http, scene):
    check("plan", answer(http, "/v1/grasps/plan", {"cloud": scene, "top_k": 5}))


def test_affordance_answers_as_pinned(http):
    step = 0.005
    points = [[x * step, y * step, 0.05] for x in range(25) for y in range(9)]
    centre = [0.06, 0.02, 0.05]
    body = {"object": {"points": points, "frame_id": "tray_link"}, "query_points": points[:12],
            "history": [{"position": centre, "force": [0.0, 0.0, -2.0], "torque": [0.0, 0.01, 0.0], "success": True},
                        {"position": [0.11, 0.02, 0.05], "force": [0.0, 0.0, -1.5], "torque": [0.0, 0.0, 0.0],
                         "success": False}]}
    check("affordance", answer(http, "/v1/affordance", body))
