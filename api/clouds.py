"""Point clouds on the wire: JSON arrays, base64 float32, or an uploaded PLY/PCD file.

A request names its cloud in exactly one of three ways:

- ``points``: ``[[x, y, z], …]`` in JSON (small clouds);
- ``points_b64``: base64 of little-endian float32, N×3 row-major (12 bytes a point);
- ``cloud_id``: the id ``POST /v1/clouds`` returned for an uploaded PLY, PCD or ``.npy``
  file (multipart field ``file``); the upload is kept ``upload_expiry`` seconds and can be
  named by any number of requests without sending it again; ``GET /v1/clouds/{id}`` gives its
  points back (the viewer draws what the server parsed, with no second parser).

Decoding is the only numerics in ``api/``: the arrays are checked (shape, finite, count) here so
a bad cloud is a 422 naming its field before anything is queued. PCD's convention of NaN for
"no return" (organised clouds) is honoured by dropping those points; everywhere else a
non-finite coordinate is an error.
"""
from __future__ import annotations

import base64
import binascii
import io
import re

import numpy as np
from fastapi import APIRouter, Depends, Path, UploadFile
from pydantic import ConfigDict, Field, model_validator

from api.base import MAX_MAGNITUDE, FrameId, MessageBody, Schema, ValidationErrorBody, Vec3
from api.cloud_files import read_pcd, read_ply
from api.context import Context, context
from api.errors import error_response
from graspdb.wire import BYTES_PER_POINT, WIRE_DTYPE, encode_b64_points
from models_store.errors import InputError
from workers.payloads import ArrayRef, array_key, get_array, put_array
from workers.shared.checks import check_xyz

CLOUD_ID = r"^[0-9a-f]{32}$"
SOURCES = ("points", "points_b64", "cloud_id")
# Whole float32 x, y, z points: 12 bytes = 16 base64 characters, no padding. Declared in the
# OpenAPI document only; the server checks it itself so the 422 says what is wrong in words.
B64_POINTS = r"^(?:[A-Za-z0-9+/]{16})+$"


def _exactly_one_source(schema: dict) -> None:
    """OpenAPI: exactly one of the three sources is given (and not null)."""
    schema["oneOf"] = [{"required": [n], "properties": {n: {"not": {"type": "null"}}}} for n in SOURCES]


class CloudIn(Schema):
    """A point cloud: exactly one of ``points``, ``points_b64``, ``cloud_id``."""

    model_config = ConfigDict(json_schema_extra=_exactly_one_source)

    points: list[Vec3] | None = Field(
        default=None, description="[[x, y, z], …] in metres", json_schema_extra={"minItems": 1}
    )
    points_b64: str | None = Field(
        default=None, description="base64 of little-endian float32 N×3 (x, y, z per point)",
        json_schema_extra={"pattern": B64_POINTS},
    )
    cloud_id: str | None = Field(
        default=None, pattern=CLOUD_ID, description="id of a cloud uploaded with POST /v1/clouds"
    )
    frame_id: FrameId = ""

    @model_validator(mode="after")
    def _one_source(self) -> "CloudIn":
        given = [n for n in SOURCES if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of points, points_b64, cloud_id"
                + (f" (got {', '.join(given)})" if given else "")
            )
        return self


def check_points(points: np.ndarray, field: str, max_points: int) -> np.ndarray:
    """``points`` as a finite (n, 3) array with 1 ≤ n ≤ ``max_points``, else InputError."""
    if points.ndim == 2 and len(points) > max_points:
        raise InputError(field, f"{len(points)} points, more than the limit of {max_points}")
    check_xyz(points, field)
    if len(points) == 0:
        raise InputError(field, "empty cloud: at least one point is needed")
    if np.abs(points).max() > MAX_MAGNITUDE:
        raise InputError(field, f"coordinates beyond ±{MAX_MAGNITUDE:g} m (wrong units?)")
    return points


def decode_b64_points(text: str, field: str, max_points: int) -> np.ndarray:
    """Base64 little-endian float32 N×3 → (n, 3) float32."""
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InputError(field, f"malformed base64 ({exc})") from None
    if len(raw) % BYTES_PER_POINT:
        raise InputError(field, f"{len(raw)} bytes is not a whole number of float32 x, y, z points "
                                f"({BYTES_PER_POINT} bytes each)")
    return check_points(np.frombuffer(raw, dtype=WIRE_DTYPE).reshape(-1, 3), field, max_points)


def decode_cloud(cloud: CloudIn, field: str, ctx: Context) -> np.ndarray | ArrayRef:
    """The cloud's points as an array, or a reference to an uploaded one (checked to exist)."""
    max_points = ctx.settings.max_points
    if cloud.points is not None:
        return check_points(np.asarray(cloud.points, dtype=np.float64).reshape(-1, 3), f"{field}.points", max_points)
    if cloud.points_b64 is not None:
        return decode_b64_points(cloud.points_b64, f"{field}.points_b64", max_points)
    if not ctx.redis.exists(array_key(cloud.cloud_id)):
        raise InputError(f"{field}.cloud_id", f"unknown or expired cloud id {cloud.cloud_id!r}")
    return ArrayRef(cloud.cloud_id)


def decode_points_list(points: list | None, field: str, ctx: Context) -> np.ndarray | None:
    """Optional JSON ``[[x, y, z], …]`` (e.g. query points) → (n, 3) float64 or None."""
    if points is None:
        return None
    return check_points(np.asarray(points, dtype=np.float64).reshape(-1, 3), field, ctx.settings.max_points)


# -- PLY / PCD files -------------------------------------------------------------------------


NPY_MAGIC = b"\x93NUMPY"


def read_npy(data: bytes, field: str = "file") -> np.ndarray:
    """An ``.npy`` file's points as (n, 3) float64: a numeric N×3 array, or a structured one
    with ``x``, ``y``, ``z`` fields. Loaded with ``allow_pickle=False`` (no code from a file)."""
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(field, f"not a readable .npy array ({exc})") from None
    if arr.dtype.names is not None:
        if not {"x", "y", "z"} <= set(arr.dtype.names):
            raise InputError(field, f".npy structured array has fields {list(arr.dtype.names)}, no x, y, z")
        return np.stack([arr[a].astype(np.float64).ravel() for a in "xyz"], axis=1)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(field, f".npy array of dtype {arr.dtype} is not numeric coordinates")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(field, f".npy array has shape {list(arr.shape)}, expected N×3 coordinates")
    return arr.astype(np.float64)


def read_cloud_file(data: bytes, max_points: int, field: str = "file") -> np.ndarray:
    """A PLY, PCD or ``.npy`` file's points (detected from its first bytes), checked like any cloud."""
    head = data[:64].lstrip()
    if data.startswith(NPY_MAGIC):
        points = read_npy(data, field)
    elif head.startswith(b"ply"):
        points = read_ply(data, max_points, field)
    elif head.startswith(b"# .PCD") or re.match(rb"(VERSION|FIELDS)\b", head):
        points = read_pcd(data, max_points, field)
    else:
        raise InputError(field, "neither a PLY, a PCD nor a .npy file")
    return check_points(points, field, max_points)


# -- upload route -----------------------------------------------------------------------------


class CloudUploaded(Schema):
    """An uploaded cloud: name it as ``{"cloud_id": id}`` in any request's cloud."""

    cloud_id: str
    points: int = Field(description="number of points stored")
    expires_in: int = Field(description="seconds the cloud is kept")


router = APIRouter(prefix="/v1/clouds", tags=["clouds"])


@router.post(
    "",
    status_code=201,
    response_model=CloudUploaded,
    responses={401: {"model": MessageBody}, 413: {"model": MessageBody}, 422: {"model": ValidationErrorBody},
               503: {"model": MessageBody}},
    summary="Upload a PLY, PCD or .npy point cloud (multipart field 'file')",
)
def upload_cloud(file: UploadFile, ctx: Context = Depends(context)) -> CloudUploaded:
    points = read_cloud_file(file.file.read(), ctx.settings.max_points)
    cloud_id = put_array(ctx.redis, points.astype(np.float32), ctx.settings.upload_expiry)
    return CloudUploaded(cloud_id=cloud_id, points=len(points), expires_in=ctx.settings.upload_expiry)


class CloudPoints(CloudUploaded):
    """An uploaded cloud's points, as the server parsed and stores them."""

    points_b64: str = Field(description="base64 of little-endian float32 N×3")


@router.get(
    "/{cloud_id}",
    response_model=CloudPoints,
    responses={401: {"model": MessageBody}, 404: {"model": MessageBody}, 503: {"model": MessageBody}},
    summary="An uploaded cloud's points (as stored: float32, the file's frame)",
)
def get_cloud(cloud_id: str = Path(pattern=CLOUD_ID, description="id POST /v1/clouds returned"),
              ctx: Context = Depends(context)):
    try:
        points = get_array(ctx.redis, cloud_id)
    except InputError:
        return error_response(404, f"unknown or expired cloud id {cloud_id!r} (uploads live "
                                   f"{ctx.settings.upload_expiry} s): upload the file again")
    return CloudPoints(cloud_id=cloud_id, points=len(points), expires_in=max(int(ctx.redis.ttl(array_key(cloud_id))), 0),
                       points_b64=encode_b64_points(points))
