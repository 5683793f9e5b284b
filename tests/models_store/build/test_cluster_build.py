"""The worker's side of a cluster build refuses an object whose configuration it would build differently."""
from __future__ import annotations

import pytest

from models_store.build.cluster_build import build_one
from models_store.build.pipeline import BuildConfig, _mesh_bytes_sha, make_catalog
from models_store.build.profiles import get_profile
from models_store.errors import StoreError
from workers.shared.gripper import Gripper

PROFILE = get_profile("tiny")


def spec(gripper: Gripper = Gripper()) -> dict:
    return {"profile": PROFILE.to_dict(), "gripper": gripper.to_dict(), "meshes": None}


def test_a_configuration_mismatch_is_refused_not_mixed_in(tmp_path):
    obj = make_catalog(PROFILE, None)[0]
    wider = Gripper(max_aperture=0.1)
    their_hash = BuildConfig(profile=PROFILE, gripper=wider).object_hash(obj, _mesh_bytes_sha(obj)[1])
    with pytest.raises(StoreError, match="differs"):
        build_one(tmp_path, spec(), obj.object_id, their_hash)
    assert not (tmp_path / "objects").exists()


def test_an_object_unknown_to_the_worker_is_refused(tmp_path):
    with pytest.raises(StoreError, match="not in this worker's catalog"):
        build_one(tmp_path, spec(), "teapot-9999", "0" * 64)
