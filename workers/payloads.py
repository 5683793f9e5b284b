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
from typing import Any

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


def pack(redis: Redis, doc: Any, expiry: int, pipe=None) -> tuple[str, list[str]]:
    """JSON text of ``doc`` with its arrays moved to Redis keys.

    Parameters
    ----------
    doc : dict / list / scalars / numpy arrays / :class:`ArrayRef`
        The request; numpy arrays anywhere in it are stored separately.
    expiry : int
        Seconds the array keys live (the job's expiry).
    pipe : redis pipeline, optional
        Writes go through it (so a job is written in one transaction).

    Returns
    -------
    text : str
        The packed document.
    keys : list of str
        Every array key it references (new and pre-existing), so the caller can extend their life.
    """
    target = pipe if pipe is not None else redis
    keys: list[str] = []

    def walk(node: Any) -> Any:
        if isinstance(node, np.ndarray):
            array_id = uuid.uuid4().hex
            target.set(array_key(array_id), array_bytes(node), ex=expiry)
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

    return json.dumps(walk(doc), allow_nan=False), keys


def unpack(redis: Redis, text: str | bytes) -> Any:
    """Inverse of :func:`pack`: the document with its arrays loaded (one round trip)."""
    doc = json.loads(text)
    refs: list[tuple[Any, Any]] = []

    def collect(node: Any, parent: Any, key: Any) -> None:
        if isinstance(node, dict):
            if set(node) == {REF}:
                refs.append((parent, key))
                return
            for k, v in node.items():
                collect(v, node, k)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                collect(v, node, i)

    root = {"doc": doc}
    collect(doc, root, "doc")
    if refs:
        ids = [parent[key][REF] for parent, key in refs]
        blobs = redis.mget([array_key(i) for i in ids])
        for (parent, key), array_id, blob in zip(refs, ids, blobs):
            if blob is None:
                raise InputError("request", f"array {array_id!r} expired before the item ran")
            parent[key] = np.load(io.BytesIO(blob), allow_pickle=False)
    return root["doc"]


class ArrayRef:
    """A reference to an array already in Redis (an uploaded cloud) to put into a document."""

    __slots__ = ("array_id",)

    def __init__(self, array_id: str):
        self.array_id = array_id
