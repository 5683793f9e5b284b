"""Arrays travel by Redis key: packed documents are small JSON, arrays come back bit-exact."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models_store.errors import InputError
from workers.payloads import ArrayRef, array_key, get_array, pack_doc, put_array, unpack_loaded


def test_pack_moves_arrays_out_and_unpack_restores_them(client):
    cloud = np.random.default_rng(0).normal(size=(5000, 3)).astype(np.float32)
    doc = {"object": cloud, "history": [{"f": np.array([0.0, 0.0, -2.0])}], "frame_id": "camera", "k": 3}
    text, new_arrays, keys = pack_doc(doc)
    assert len(text) < 300 and keys == list(new_arrays) and len(keys) == 2  # references, not 60 kB of numbers
    back = unpack_loaded(text, new_arrays)
    np.testing.assert_array_equal(back["object"], cloud)
    assert back["object"].dtype == np.float32
    np.testing.assert_array_equal(back["history"][0]["f"], [0.0, 0.0, -2.0])
    assert (back["frame_id"], back["k"]) == ("camera", 3)
    client.mset(new_arrays)
    from_redis = dict(zip(keys, client.mget(keys)))
    np.testing.assert_array_equal(unpack_loaded(text, from_redis)["object"], cloud)  # the same, read from Redis


def test_an_uploaded_array_is_referenced_not_copied(client):
    array_id = put_array(client, np.eye(3), expiry=30)
    text, new_arrays, keys = pack_doc({"object": ArrayRef(array_id)})
    assert json.loads(text) == {"object": {"$array": array_id}} and keys == [array_key(array_id)] and not new_arrays
    np.testing.assert_array_equal(unpack_loaded(text, {keys[0]: client.get(keys[0])})["object"], np.eye(3))


def test_expired_array_is_an_input_error(client):
    with pytest.raises(InputError, match="expired"):
        unpack_loaded(json.dumps({"object": {"$array": "0" * 32}}), {array_key("0" * 32): None})
    with pytest.raises(InputError, match="unknown or expired") as err:
        get_array(client, "f" * 32, "object.cloud_id")
    assert err.value.field == "object.cloud_id"


def test_nan_and_object_arrays_are_refused(client):
    with pytest.raises(ValueError):
        pack_doc({"x": float("nan")})
    with pytest.raises(TypeError, match="pickle"):
        pack_doc({"x": np.array([object()])})
