"""The binary cloud format on the wire, shared by the gateway (decoding) and the client (encoding).

``points_b64`` (and ``normals_b64``) are base64 of little-endian float32, N×3 row-major: 12 bytes a
point, about a third of the JSON text and parsed without a number parser. Numpy only, so the
client imports nothing of the server.
"""
from __future__ import annotations

import base64

import numpy as np

WIRE_DTYPE = np.dtype("<f4")
BYTES_PER_POINT = 3 * WIRE_DTYPE.itemsize


def encode_b64_points(points: np.ndarray) -> str:
    """(n, 3) float → base64 little-endian float32 (what ``api.clouds.decode_b64_points`` reads)."""
    return base64.b64encode(np.ascontiguousarray(points, dtype=WIRE_DTYPE).tobytes()).decode()
