"""Large arrays travel between API and workers by Redis key, never inside a task message.

A request document (a JSON-like dict) is *packed* before it is written to Redis: every numpy
array in it is saved as ``.npy`` bytes under its own key ``graspdb:array:<id>`` and replaced by
a reference ``{"$array": "<id>"}``. The worker *unpacks* it back into arrays. ``.npy`` keeps the
dtype and shape, loads with ``allow_pickle=False`` (no code from the wire), and costs one copy.
Uploaded clouds (``POST /v1/clouds``) are arrays stored the same way, so a request can name
one by id and no bytes are copied again.
"""
from __future__ import annotations

import io
import json
import uuid
from typing import Any, Mapping, NamedTuple

import numpy as np
from redis import Redis

from models_store.errors import InputError

ARRAY_PREFIX = "graspdb:array:"
REF = "$array"


def array_key(array_id: str) -> str:
    """Redis key of a stored array."""
    return ARRAY_PREFIX + array_id


def array_bytes(arr: np.ndarray) -> bytes:
    """``.npy`` serialisation of a numeric array (object arrays are refused)."""
    if arr.dtype == object:
        raise TypeError("object arrays would need pickle")
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def put_array(redis: Redis, arr: np.ndarray, expiry: int) -> str:
    """Store ``arr`` under a new key living ``expiry`` seconds; returns its id."""
    array_id = uuid.uuid4().hex
    redis.set(array_key(array_id), array_bytes(arr), ex=expiry)
    return array_id


def get_array(redis: Redis, array_id: str, field: str = "array") -> np.ndarray:
    """Load a stored array; :class:`InputError` on ``field`` when it expired or never existed."""
    data = redis.get(array_key(array_id))
    if data is None:
        raise InputError(field, f"unknown or expired array id {array_id!r}")
    return np.load(io.BytesIO(data), allow_pickle=False)


class Packed(NamedTuple):
    """A request document ready to be written: its JSON text and the arrays it references.

    Attributes
    ----------
    text : str
        The document with every array replaced by ``{"$array": id}``.
    new_arrays : dict of str to bytes
        Key → ``.npy`` bytes of each array the document carried (to be written).
    keys : list of str
        Every array key it references, new and pre-existing (uploaded clouds), so the writer can
        extend their life and a reader can load them.
    """

    text: str
    new_arrays: dict[str, bytes]
    keys: list[str]


def pack_doc(doc: Any) -> Packed:
    """:class:`Packed` form of ``doc`` (dict / list / scalars / numpy arrays / :class:`ArrayRef`);
    writes nothing. Raises ValueError for NaN or infinity, TypeError for object arrays."""
    new_arrays: dict[str, bytes] = {}
    keys: list[str] = []

    def walk(node: Any) -> Any:
        if isinstance(node, np.ndarray):
            array_id = uuid.uuid4().hex
            new_arrays[array_key(array_id)] = array_bytes(node)
            keys.append(array_key(array_id))
            return {REF: array_id}
        if isinstance(node, ArrayRef):
            keys.append(array_key(node.array_id))
            return {REF: node.array_id}
        if isinstance(node, dict):
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, (list, tuple)):
            return [walk(v) for v in node]
        return node

    return Packed(json.dumps(walk(doc), allow_nan=False), new_arrays, keys)


def unpack_loaded(text: str | bytes, blobs: Mapping[str, bytes | None]) -> Any:
    """The document of packed ``text`` with its arrays loaded from ``blobs`` (array key →
    ``.npy`` bytes, None for a key that expired: :class:`InputError`)."""
    doc = json.loads(text)
    root = {"doc": doc}

    def fill(node: Any, parent: Any, key: Any) -> None:
        if isinstance(node, dict):
            if set(node) == {REF}:
                blob = blobs.get(array_key(node[REF]))
                if blob is None:
                    raise InputError("request", f"array {node[REF]!r} expired before the item ran")
                parent[key] = np.load(io.BytesIO(blob), allow_pickle=False)
                return
            for k, v in node.items():
                fill(v, node, k)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                fill(v, node, i)

    fill(doc, root, "doc")
    return root["doc"]


class ArrayRef:
    """A reference to an array already in Redis (an uploaded cloud) to put into a document."""

    __slots__ = ("array_id",)

    def __init__(self, array_id: str):
        self.array_id = array_id
