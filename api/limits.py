"""The request body limit (``GRASPDB_MAX_BODY_BYTES``): 413 with a JSON message, before parsing.

A declared ``Content-Length`` over the limit is refused at once, without reading the body; a
body without one (chunked) is counted while it is read and refused as soon as it passes the
limit, so an oversize upload never sits whole in memory. Installed inside the API-key check, so
a caller without the key learns nothing, not even the limit.
"""
from __future__ import annotations

import json

from fastapi import HTTPException


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` mid-body; FastAPI passes HTTPExceptions through body parsing."""

    def __init__(self, limit: int):
        super().__init__(413, too_large(limit))


def too_large(limit: int) -> str:
    return f"request body over the limit of {limit} bytes"


class BodyLimitMiddleware:
    """413 for a request whose body is over ``max_bytes``."""

    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.max_bytes:
            body = json.dumps({"detail": too_large(self.max_bytes)}).encode()
            await send({"type": "http.response.start", "status": 413,
                        "headers": [(b"content-type", b"application/json"),
                                    (b"content-length", str(len(body)).encode()),
                                    (b"connection", b"close")]})
            await send({"type": "http.response.body", "body": body})
            return
        received = 0

        async def counting_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        await self.app(scope, counting_receive, send)
