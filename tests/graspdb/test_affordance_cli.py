"""``graspdb affordance``: the same answer as the endpoint, from files or the store's dataset."""
from __future__ import annotations

import json

import numpy as np
import pytest

from graspdb.cli import main
from models_store.build.affordance import write_affordance_artifacts
from models_store.build.suction import SHAPES

POINTS = SHAPES["square"].top_points()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A directory holding only the affordance part of a tiny store (all the command reads)."""
    root = tmp_path_factory.mktemp("store")
    write_affordance_artifacts(root, profile="tiny", seed=0, progress=False)
    return root


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_request_file_gives_the_endpoint_answer(store, tmp_path, capsys):
    body = {"object": {"points": POINTS.tolist()},
            "history": [{"position": [0.04, 0.04, 0.04], "force": [0, 0, -0.8], "torque": [0, 0, 0],
                         "success": True}],
            "query_points": POINTS[:3].tolist()}
    (tmp_path / "req.json").write_text(json.dumps(body))
    code, out, _ = run(capsys, "affordance", "--request", tmp_path / "req.json", "--store", store)
    answer = json.loads(out)
    assert code == 0 and len(answer["probabilities"]) == 3
    assert set(answer) == {"probabilities", "com", "mass", "next_best"}
    np.testing.assert_allclose(answer["com"]["position"], [0.04, 0.04, 0.02], atol=1e-9)


def test_points_file_scores_every_point(store, tmp_path, capsys):
    np.save(tmp_path / "top.npy", POINTS)
    code, out, _ = run(capsys, "affordance", "--points", tmp_path / "top.npy", "--store", store)
    assert code == 0 and len(json.loads(out)["probabilities"]) == len(POINTS)


def test_store_configuration_with_explored_attempts(store, capsys):
    code, out, _ = run(capsys, "affordance", "--config", 2, "--explore", 4, "--store", store)
    answer = json.loads(out)
    assert code == 0 and len(answer["next_best"]) == 3 and answer["mass"]["value"] > 0


def test_bad_history_is_an_error_naming_the_field(store, tmp_path, capsys):
    np.save(tmp_path / "top.npy", POINTS)
    (tmp_path / "h.json").write_text(json.dumps(
        [{"position": [0.04, 0.04, 0.04], "force": [0, 0, -5000], "torque": [0, 0, 0], "success": True}]))
    code, _, err = run(capsys, "affordance", "--points", tmp_path / "top.npy", "--history",
                       tmp_path / "h.json", "--store", store)
    assert code == 2 and "history[0].force" in err
    code, _, err = run(capsys, "affordance", "--config", 999, "--store", store)
    assert code == 2 and "--config must be in [0, 27)" in err
