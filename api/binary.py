"""Clouds as a binary body: ``application/octet-stream`` (little-endian float32 x, y, z, 12 bytes a
point) or ``application/x-npy`` (an ``.npy`` N×3 array; an octet-stream body starting with the
``.npy`` magic is read as one too).

``POST /v1/clouds`` takes either as its body, besides a multipart file. Every planning endpoint
whose request has one cloud takes it too: the body is the cloud, the query parameters
``viewpoint=x,y,z`` (or the ``X-Viewpoint`` header) and ``frame_id`` complete it and ``request``
(JSON) holds the request's other fields. A frame is then 3.7 MB on the wire, not 4.9 MB of
base64 inside JSON. The gateway checks the points as any cloud (4xx naming ``body``,
``query.viewpoint`` or ``query.request``), keeps them as an upload and hands the endpoint the
JSON request naming them by ``cloud_id``: from there the path is the JSON one.
"""
from __future__ import annotations

import json
from urllib.parse import parse_qsl

import numpy as np
from fastapi import FastAPI, HTTPException
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from redis.exceptions import RedisError

from api.clouds import NPY_MAGIC, CloudIn, check_points, read_npy
from api.errors import error_response, validation_error
from graspdb.wire import BYTES_PER_POINT, WIRE_DTYPE
from models_store.errors import InputError
from workers.payloads import put_array

#: The binary media types a cloud may come as.
OCTET, NPY = "application/octet-stream", "application/x-npy"
UPLOAD_PATH = "/v1/clouds"
#: Query parameters of a binary planning request (its cloud's viewpoint and frame, the other fields).
QUERY = ("viewpoint", "frame_id", "request")


def decode_binary(data: bytes, media: str, max_points: int, field: str = "body") -> np.ndarray:
    """A binary body's points ``(n, 3)`` float32, checked as any cloud (InputError naming ``field``)."""
    if media == NPY or data.startswith(NPY_MAGIC):
        points = read_npy(data, field).astype(np.float32)
    elif len(data) % BYTES_PER_POINT:
        raise InputError(field, f"{len(data)} bytes is not a whole number of float32 x, y, z points "
                                f"({BYTES_PER_POINT} bytes each)")
    else:
        points = np.frombuffer(data, dtype=WIRE_DTYPE).reshape(-1, 3)
    return check_points(points, field, max_points)


def parse_viewpoint(text: str, field: str = "query.viewpoint") -> list[float]:
    """``"x,y,z"`` → three finite floats (InputError naming ``field``)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(field, f"expected three numbers x,y,z, got {text[:80]!r}") from None
    if len(values) != 3 or not np.isfinite(values).all():
        raise InputError(field, f"expected three finite numbers x,y,z, got {text[:80]!r}")
    return values


def request_document(params: dict[str, str], headers: dict[bytes, bytes], cloud_field: str, cloud_id: str) -> dict:
    """The JSON request a binary planning request stands for: ``request`` with the cloud named by ``cloud_id``."""
    try:
        doc = json.loads(params.get("request", "{}"))
    except ValueError as exc:
        raise InputError("query.request", f"not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError("query.request", "expected a JSON object of the request's fields other than its cloud")
    if cloud_field in doc:
        raise InputError(f"query.request.{cloud_field}", "the cloud is the body: leave it out of request")
    cloud: dict = {"cloud_id": cloud_id}
    viewpoint = params.get("viewpoint") or headers.get(b"x-viewpoint", b"").decode("latin-1")
    if viewpoint:
        cloud["viewpoint"] = parse_viewpoint(viewpoint)
    if "frame_id" in params:
        cloud["frame_id"] = params["frame_id"]
    return doc | {cloud_field: cloud}


def cloud_fields(kinds: dict) -> dict[str, str]:
    """Path → name of the request's one cloud field, of every kind whose request has exactly one."""
    out = {}
    for kind in kinds.values():
        names = [n for n, f in kind.request_model.model_fields.items()
                 if isinstance(f.annotation, type) and issubclass(f.annotation, CloudIn)]
        if len(names) == 1:
            out[kind.path] = names[0]
    return out


class BinaryCloudMiddleware:
    """Answers a binary ``POST /v1/clouds`` itself and turns a binary planning request into its JSON one."""

    def __init__(self, app, paths: dict[str, str]):
        self.app = app
        self.paths = paths

    async def __call__(self, scope, receive, send):
        headers = dict(scope.get("headers", ())) if scope["type"] == "http" else {}
        media = headers.get(b"content-type", b"").split(b";")[0].strip().decode("latin-1").lower()
        path = scope.get("path", "")
        if scope["type"] != "http" or scope["method"] != "POST" or media not in (OCTET, NPY) \
                or (path != UPLOAD_PATH and path not in self.paths):
            await self.app(scope, receive, send)
            return
        chunks, more = [], True
        try:
            while more:
                message = await receive()
                chunks.append(message.get("body", b""))
                more = message.get("more_body", False)
        except HTTPException as exc:  # the body limit, counted while reading (api.limits)
            await self._answer(scope, receive, send, error_response(exc.status_code, str(exc.detail)))
            return
        ctx = scope["app"].state.ctx
        params = dict(parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True))
        try:
            if path != UPLOAD_PATH:
                request_document(params, headers, self.paths[path], "0" * 32)  # its errors before storing anything
            # decoding and the Redis write of MBs in the thread pool, as a JSON body's are
            points, cloud_id = await run_in_threadpool(self._store, ctx, b"".join(chunks), media)
        except InputError as exc:
            await self._answer(scope, receive, send, validation_error(exc.field.split("."), exc.message))
            return
        except RedisError:
            await self._answer(scope, receive, send, error_response(503, "the store of uploads (Redis) is unreachable"))
            return
        if path == UPLOAD_PATH:
            body = {"cloud_id": cloud_id, "points": len(points), "expires_in": ctx.settings.upload_expiry}
            await self._answer(scope, receive, send, JSONResponse(body, status_code=201))
            return
        body = json.dumps(request_document(params, headers, self.paths[path], cloud_id)).encode()
        rest = [(k, v) for k, v in scope["headers"] if k not in (b"content-type", b"content-length")]
        scope = dict(scope, headers=[*rest, (b"content-type", b"application/json"),
                                     (b"content-length", str(len(body)).encode())])
        sent = False

        async def replay():
            nonlocal sent
            if sent:
                return await receive()
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)

    @staticmethod
    def _store(ctx, data: bytes, media: str) -> tuple[np.ndarray, str]:
        """The body's checked points and the id they are kept under (``upload_expiry`` seconds)."""
        points = decode_binary(data, media, ctx.settings.max_points)
        return points, put_array(ctx.redis, points, ctx.settings.upload_expiry)

    @staticmethod
    async def _answer(scope, receive, send, response) -> None:
        await response(scope, receive, send)


def declare(app: FastAPI, paths: dict[str, str]) -> None:
    """Add the binary bodies and their query parameters to the OpenAPI document of ``app``."""
    base = app.openapi
    binary = {"schema": {"type": "string", "format": "binary"}}
    described = {
        "viewpoint": "binary body: the sensor origin x,y,z in the cloud's frame, m (or header X-Viewpoint)",
        "frame_id": "binary body: the cloud's frame, echoed",
        "request": "binary body: the request's other fields as a JSON object, e.g. {\"top_k\": 5}",
    }

    def openapi() -> dict:
        doc = base()
        if doc.get("x-binary-clouds"):
            return doc
        for path in (UPLOAD_PATH, *paths):
            operation = doc["paths"][path]["post"]
            content = operation.setdefault("requestBody", {"required": True}).setdefault("content", {})
            content[OCTET] = binary
            content[NPY] = binary
            if path != UPLOAD_PATH:
                operation.setdefault("parameters", []).extend(
                    {"name": name, "in": "query", "required": False, "schema": {"type": "string"},
                     "description": text} for name, text in described.items())
        doc["x-binary-clouds"] = True
        return doc

    app.openapi = openapi
