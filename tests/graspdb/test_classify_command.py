"""``graspdb classify`` / ``graspdb retrieve``: the API's JSON on stdout, bad input a named error (exit 2)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from graspdb.cli import build_parser, glue_negative_values, main
from models_store.store import Store
from tests.scenes import box_view
from workers.classify.service import classify_cloud, load_classifier


@pytest.fixture(scope="module")
def cloud(tmp_path_factory):
    points, eye = box_view()
    path = tmp_path_factory.mktemp("scene") / "box.npy"
    np.save(path, points)
    return path, points, eye


def test_classify_json_is_the_classify_function(cloud, tiny_store, capsys):
    path, points, eye = cloud
    code = main(["classify", str(path), "--viewpoint", ",".join(map(str, eye)), "--top-k", "3",
                 "--max-candidates", "10", "--store", str(tiny_store), "--json"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == classify_cloud(load_classifier(Store.open(tiny_store)), points, eye, top_k=3, max_candidates=10)


def test_retrieve_takes_classify_output_as_grasps(cloud, tiny_store, tmp_path, capsys):
    path, _, eye = cloud
    viewpoint = ",".join(map(str, eye))
    main(["classify", str(path), "--viewpoint", viewpoint, "--top-k", "2", "--max-candidates", "10",
          "--store", str(tiny_store), "--json"])
    top = tmp_path / "top.json"
    top.write_text(capsys.readouterr().out)
    assert main(["retrieve", str(path), "--viewpoint", viewpoint, "--grasps", str(top), "--positive-only",
                 "--store", str(tiny_store), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["results"]
    # a client pose's template sits where its axis first meets the surface, within 5 mm of the
    # sampled origin: a nearby template, so a similar (not identical) forest score
    sampled = [g["score"] for g in json.loads(top.read_text())["grasps"]]
    assert [r["grasp"]["score"] for r in results] == pytest.approx(sampled, abs=0.1)
    assert all(e["label"] == 1 for r in results for e in r["exemplars"])


def test_missing_viewpoint_is_a_named_cli_error(cloud, tiny_store, capsys):
    path, _, _ = cloud
    assert main(["classify", str(path), "--store", str(tiny_store)]) == 2
    assert "cloud.viewpoint" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["classify", "retrieve"])
def test_a_viewpoint_with_a_negative_first_coordinate_is_parsed_as_typed(command):
    # argparse alone refuses "--viewpoint -0.6,0.2,0.5" as an unknown option
    argv = [command, "c.ply", "--viewpoint", "-0.6,0.2,0.5", "--max-candidates", "7"]
    args = build_parser().parse_args(glue_negative_values(argv))
    assert args.viewpoint == [-0.6, 0.2, 0.5] and args.max_candidates == 7


def test_negative_values_are_joined_only_to_a_preceding_long_option():
    assert glue_negative_values(["prototypes", "--workspace-min", "-1,-1,0", "-h"]) == \
        ["prototypes", "--workspace-min=-1,-1,0", "-h"]
    assert glue_negative_values(["--viewpoint=-1,0,1", "-2"]) == ["--viewpoint=-1,0,1", "-2"]
