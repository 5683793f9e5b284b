"""``graspdb prototypes fit|list``: the API's JSON on stdout, bad input a named error (exit 2)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from graspdb.cli import main
from models_store.store import Store
from tests.scenes import box_view
from workers.prototypes.artifacts import load_prototype_model
from workers.prototypes.service import fit_cloud


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    points, eye = box_view(pixels=120)
    path = tmp_path_factory.mktemp("scene") / "box.npy"
    np.save(path, points)
    return path, points, eye


def test_fit_json_is_the_fit_function(cloud, tiny_store, capsys):
    path, points, eye = cloud
    code = main(["prototypes", "fit", str(path), "--viewpoint", ",".join(map(str, eye)), "--top-k", "2",
                 "--store", str(tiny_store), "--json"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == fit_cloud(load_prototype_model(Store.open(tiny_store)), points, eye, top_k=2)
    assert 1 <= len(printed["fits"]) <= 2 and printed["fits"][0]["grasp"]["pose"]["position"][2] > 0


def test_fit_table_names_the_prototypes(cloud, tiny_store, capsys):
    path, _, eye = cloud
    assert main(["prototypes", "fit", str(path), "--viewpoint", ",".join(map(str, eye)), "--top-k", "1",
                 "--store", str(tiny_store)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("prototype") and out[1].split("/")[0] in ("top", "side")


def test_a_workspace_without_the_object_is_a_named_cli_error(cloud, tiny_store, capsys):
    path, _, eye = cloud
    assert main(["prototypes", "fit", str(path), "--viewpoint", ",".join(map(str, eye)), "--workspace",
                 "1,1,1,2,2,2", "--store", str(tiny_store)]) == 2
    assert "workspace" in capsys.readouterr().err


def test_list_json_is_the_dictionary(tiny_store, capsys):
    assert main(["prototypes", "list", "--store", str(tiny_store), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    d = load_prototype_model(Store.open(tiny_store)).dictionary
    assert [p["id"] for p in doc["prototypes"]] == d.ids
    assert sum(p["cluster_size"] for p in doc["prototypes"]) == int(d.cluster_size.sum())
