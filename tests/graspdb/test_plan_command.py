"""``graspdb plan``: the API's JSON on stdout; bad input a named error (exit 2)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from graspdb.cli import main
from models_store.store import Store
from tests.store_views import object_of, stored_view
from workers.fusion.model import load_fusion_model
from workers.fusion.planner import plan_cloud


@pytest.fixture(scope="module")
def fruit(tiny_store):
    return object_of(Store.open(tiny_store), "fruit")


@pytest.fixture(scope="module")
def cloud(tiny_store, fruit, tmp_path_factory):
    points, eye = stored_view(Store.open(tiny_store), fruit)
    path = tmp_path_factory.mktemp("scene") / "fruit.npy"
    np.save(path, points)
    return path, points, eye


def viewpoint(eye) -> str:
    return ",".join(map(repr, map(float, eye)))


def test_plan_json_is_the_planner_function(cloud, tiny_store, fruit, capsys):
    path, points, eye = cloud
    code = main(["plan", str(path), "--viewpoint=" + viewpoint(eye), "--top-k", "3", "--exclude-object", fruit,
                 "--representation", "cluster", "--representation", "recognition", "--store", str(tiny_store),
                 "--json"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    direct = plan_cloud(load_fusion_model(Store.open(tiny_store)), points, eye, top_k=3, exclude_objects=[fruit],
                        representations=["cluster", "recognition"])
    assert printed == json.loads(json.dumps(direct))
    assert len(printed["grasps"]) == 3 and fruit not in [h["object_id"] for h in printed["hypotheses"]]


def test_naive_table_names_the_top_hypothesis(cloud, tiny_store, fruit, capsys):
    path, _, eye = cloud
    assert main(["plan", str(path), "--viewpoint=" + viewpoint(eye), "--naive", "--store", str(tiny_store)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"hypotheses: {fruit}") and "recognition:" + fruit in out


def test_unknown_object_is_a_named_cli_error(cloud, tiny_store, capsys):
    path, _, eye = cloud
    code = main(["plan", str(path), "--viewpoint=" + viewpoint(eye), "--exclude-object", "nope", "--store",
                 str(tiny_store)])
    assert code == 2 and "exclude_objects[0]" in capsys.readouterr().err
