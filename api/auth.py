"""Optional API key: with ``GRASPDB_API_KEY`` set, every ``/v1`` request needs ``X-API-Key``.

Checked in ASGI middleware, before routing and body parsing, so a caller without the key
learns nothing — not even whether its body would have validated. Health endpoints and the
OpenAPI document stay open (load balancers and client generators need them). The comparison is
constant-time.
"""
from __future__ import annotations

import hmac
import json

HEADER = "X-API-Key"
PROTECTED_PREFIX = "/v1/"


class APIKeyMiddleware:
    """401 for a ``/v1`` request whose ``X-API-Key`` is missing or wrong."""

    def __init__(self, app, api_key: str):
        self.app = app
        self.key = api_key.encode()

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["path"].startswith(PROTECTED_PREFIX):
            given = dict(scope["headers"]).get(HEADER.lower().encode(), b"")
            if not hmac.compare_digest(given, self.key):
                body = json.dumps({"detail": f"missing or invalid {HEADER} header"}).encode()
                await send({
                    "type": "http.response.start",
                    "status": 401,
                    "headers": [
                        (b"content-type", b"application/json"),
                        (b"content-length", str(len(body)).encode()),
                        (b"www-authenticate", HEADER.encode()),
                    ],
                })
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


def security_scheme() -> dict:
    """The OpenAPI security scheme the app declares when a key is configured."""
    return {"ApiKey": {"type": "apiKey", "in": "header", "name": HEADER}}
