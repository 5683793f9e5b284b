"""``graspdb store info|verify|grasps`` on the real tiny store."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from graspdb.cli import main
from models_store.store import Store

INFO_KEYS = {"objects", "object_ids", "categories", "sets", "grasps", "positive_fraction", "templates",
             "feature_dim", "gripper", "format_version"}


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_json_has_the_issue_keys_with_consistent_counts(tiny_store, capsys):
    code, out, _ = run(capsys, "store", "info", str(tiny_store), "--json")
    info = json.loads(out)
    assert code == 0 and INFO_KEYS <= info.keys()
    assert info["objects"] == len(info["object_ids"]) == sum(info["categories"].values()) == sum(info["sets"].values())
    assert info["objects"] >= 12 and len(info["categories"]) >= 6
    assert info["feature_dim"] == 900 and info["gripper"]["max_aperture"] == 0.085
    assert 0.0 < info["positive_fraction"] < 1.0
    # per set: positives over grasps of the set's objects, weighted back to the overall fraction
    per_set = info["set_positive_fraction"]
    assert set(per_set) == set(info["sets"])
    store = Store.open(tiny_store, verify=False)
    grasps = {k: sum(o["grasps"] for o in store.manifest["objects"] if o["set"] == k) for k in per_set}
    assert sum(per_set[k] * grasps[k] for k in per_set) == pytest.approx(info["positive_grasps"])


def test_verify_passes_and_fails_on_a_tampered_copy(tiny_store, tmp_path, capsys):
    assert run(capsys, "store", "verify", str(tiny_store))[0] == 0
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy)
    victim = copy / "exemplars" / "label.npy"
    data = bytearray(victim.read_bytes())
    data[-1] ^= 1
    victim.write_bytes(bytes(data))
    code, _, err = run(capsys, "store", "verify", str(copy))
    assert code == 1 and "exemplars/label.npy" in err


def test_grasps_json_gives_the_mesh_and_labelled_object_frame_grasps(tiny_store, capsys):
    object_id = Store.open(tiny_store).object_ids[0]
    code, out, _ = run(capsys, "store", "grasps", object_id, "--store", str(tiny_store), "--json")
    doc = json.loads(out)
    assert code == 0 and doc["mesh"].endswith(".ply")
    stored = Store.open(tiny_store).object_array(object_id, "grasp_label").ravel()
    assert [g["label"] for g in doc["grasps"]] == stored.tolist()
    first = np.array(doc["grasps"][0]["matrix"])
    np.testing.assert_allclose(first[:3, :3] @ first[:3, :3].T, np.eye(3), atol=1e-5)
    assert all(0.0 <= g["probability"] <= 1.0 for g in doc["grasps"])


def test_grasps_of_an_unknown_object_is_a_clear_error(tiny_store, capsys):
    code, _, err = run(capsys, "store", "grasps", "no-such-object", "--store", str(tiny_store))
    assert code == 2 and "unknown object 'no-such-object'" in err


def test_report_tables_count_every_positive_grasp_and_compare_with_an_earlier_report(tiny_store, tmp_path, capsys):
    first = tmp_path / "first"
    assert run(capsys, "store", "report", str(tiny_store), "--out", str(first))[0] == 0
    doc = json.loads((first / "store.json").read_text())
    store = Store.open(tiny_store, verify=False)
    total = sum(o["positive_grasps"] for o in store.manifest["objects"])
    assert sum(sum(r["positive_by_standoff"]) for r in doc["splits"]) == total
    assert sum(doc["outcomes"].values()) == pytest.approx(1.0)
    second = tmp_path / "second"
    assert run(capsys, "store", "report", str(tiny_store), "--out", str(second), "--compare",
               str(first / "store.json"))[0] == 0
    md = (second / "store.md").read_text()
    assert "before |" in md and "| unreachable |" in md
