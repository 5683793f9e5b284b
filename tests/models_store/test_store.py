"""Store format: checksums, atomic manifest, refusal of half-written and tampered stores."""
import json

import numpy as np
import pytest

from models_store.errors import StoreError
from models_store.store import (
    FORMAT_VERSION,
    MANIFEST,
    Store,
    checksum_tree,
    manifest_version,
    save_arrays,
    verify_store,
    write_json_atomic,
)


def make_store(root):
    """A minimal store written with the real format functions (two arrays, one object)."""
    save_arrays(root / "objects" / "box-0000", {"grasp_label": np.array([[[1, 0]]], dtype=np.uint8)})
    save_arrays(root / "exemplars", {"label": np.array([[1, 0]], dtype=np.uint8)})
    manifest = {
        "format_version": FORMAT_VERSION, "complete": True, "profile": "test", "seed": 0,
        "objects": [{"id": "box-0000", "category": "box", "set": "small", "split": "train",
                     "mesh": "objects/box-0000/mesh.ply", "grasps": 2, "positive_grasps": 1}],
        "counts": {"grasps": 2, "positive_grasps": 1, "templates": 1, "views": 1, "feature_dim": 900},
        "standoffs": [0.008, 0.02], "n_rolls": 8, "gripper": {}, "template": {}, "labeller": {},
        "table_clearance": 0.003, "origin_voxel": 0.015,
        "files": checksum_tree(root, ["objects", "exemplars"]),
    }
    write_json_atomic(root / MANIFEST, manifest)
    return manifest


def test_sound_store_verifies_and_loads(tmp_path):
    make_store(tmp_path)
    assert verify_store(tmp_path) == []
    store = Store.open(tmp_path)
    assert store.object_ids == ["box-0000"]
    assert store.array("exemplars/label").tolist() == [[1, 0]]
    summary = store.summary()
    assert summary["positive_fraction"] == 0.5 and summary["categories"] == {"box": 1}
    assert summary["set_positive_fraction"] == {"small": 0.5}


def test_tampered_array_is_refused_naming_the_file(tmp_path):
    make_store(tmp_path)
    path = tmp_path / "exemplars" / "label.npy"
    data = bytearray(path.read_bytes())
    data[-1] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(StoreError, match=r"exemplars/label.npy: checksum mismatch"):
        Store.open(tmp_path)


def test_missing_file_is_refused(tmp_path):
    make_store(tmp_path)
    (tmp_path / "objects" / "box-0000" / "grasp_label.npy").unlink()
    with pytest.raises(StoreError, match=r"grasp_label.npy: missing"):
        Store.open(tmp_path)


def test_half_written_store_without_manifest_is_refused(tmp_path):
    make_store(tmp_path)
    (tmp_path / MANIFEST).unlink()
    with pytest.raises(StoreError, match="manifest.json: missing"):
        Store.open(tmp_path)


def test_incomplete_manifest_is_refused(tmp_path):
    manifest = make_store(tmp_path)
    write_json_atomic(tmp_path / MANIFEST, manifest | {"complete": False})
    with pytest.raises(StoreError, match="build not complete"):
        Store.open(tmp_path)


def test_a_partial_store_opens_only_when_asked_for_with_the_stages_it_holds(tmp_path):
    manifest = make_store(tmp_path)
    write_json_atomic(tmp_path / MANIFEST, manifest | {"complete": False, "models": {"affordance": {}, "forests": {}}})
    with pytest.raises(StoreError, match="build not complete"):
        Store.open(tmp_path)
    store = Store.open(tmp_path, partial=True)
    assert not store.complete and store.stages == ["affordance", "forests"]
    (tmp_path / "exemplars" / "label.npy").write_bytes(b"tampered")
    with pytest.raises(StoreError, match="checksum mismatch"):  # partial is not unverified
        Store.open(tmp_path, partial=True)


def test_the_manifest_version_changes_with_every_rewrite_even_within_one_clock_tick(tmp_path):
    # What a partial store's reader compares to know the build wrote a stage: two atomic writes
    # a few microseconds apart (a reused stage) must not look alike.
    assert manifest_version(tmp_path) is None
    manifest = make_store(tmp_path)
    first = manifest_version(tmp_path)
    write_json_atomic(tmp_path / MANIFEST, manifest | {"models": {"forests": {}}})
    assert manifest_version(tmp_path) not in (None, first)


def test_other_format_version_is_refused(tmp_path):
    manifest = make_store(tmp_path)
    write_json_atomic(tmp_path / MANIFEST, manifest | {"format_version": 99})
    with pytest.raises(StoreError, match="format_version 99"):
        Store.open(tmp_path)


def test_corrupt_manifest_json_is_refused(tmp_path):
    make_store(tmp_path)
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(StoreError, match="not valid JSON"):
        Store.open(tmp_path)


def test_arrays_are_saved_without_pickle(tmp_path):
    with pytest.raises(TypeError, match="pickle"):
        save_arrays(tmp_path, {"bad": np.array([{"a": 1}], dtype=object)})
    save_arrays(tmp_path, {"ok": np.arange(3)})
    header = (tmp_path / "ok.npy").read_bytes()[:128]
    assert b"'descr': '<i8'" in header


def test_atomic_json_leaves_no_temporary_file(tmp_path):
    write_json_atomic(tmp_path / "x.json", {"a": 1})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]
