"""The 3-D web viewer: ``GET /viewer`` and the static files under ``/static``.

The page (``api/static/viewer``: plain ES modules on three.js, vendored in
``api/static/vendor``) talks to the same ``/v1`` API a robot does, so with ``GRASPDB_API_KEY``
set it asks for the key once and sends it as ``X-API-Key``; the page and its assets hold no
data and stay open, like ``/docs``. ``/viewer?job=<id>`` opens an existing job.
"""
from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parent / "static"
STATIC_URL = "/static"

router = APIRouter(include_in_schema=False)


@router.get("/viewer")
def viewer_page() -> FileResponse:
    # no-cache: a browser revalidates the page (cheap, ETag) so it never runs an old viewer
    return FileResponse(STATIC_DIR / "viewer" / "index.html", headers={"Cache-Control": "no-cache"})


def static_files() -> StaticFiles:
    """The ``/static`` mount: the viewer's modules and the vendored libraries."""
    return StaticFiles(directory=STATIC_DIR)
