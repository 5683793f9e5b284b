"""Cloud decoding: base64 float32, JSON arrays, PLY and PCD files (known points, known errors)."""
from __future__ import annotations

import base64

import numpy as np
import pytest

from api.clouds import check_points, decode_b64_points, read_cloud_file
from graspdb.wire import encode_b64_points
from models_store.errors import InputError

POINTS = np.array([[0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [1.5, 2.5, -3.5]])


def test_b64_roundtrip_is_little_endian_float32_rows():
    text = encode_b64_points(POINTS)
    assert base64.b64decode(text) == POINTS.astype("<f4").tobytes()
    np.testing.assert_array_equal(decode_b64_points(text, "cloud.points_b64", 10), POINTS.astype(np.float32))


@pytest.mark.parametrize(
    "text, message",
    [
        ("not base64!", "malformed base64"),
        (base64.b64encode(b"\x00" * 13).decode(), "not a whole number"),
        ("", "empty cloud"),
        (encode_b64_points(np.array([[0.0, np.nan, 0.0]])), "NaN or infinite"),
        (encode_b64_points(np.array([[np.inf, 0.0, 0.0]])), "NaN or infinite"),
    ],
)
def test_bad_b64_names_the_field(text, message):
    with pytest.raises(InputError, match=message) as err:
        decode_b64_points(text, "cloud.points_b64", 10)
    assert err.value.field == "cloud.points_b64"


def test_point_limit_is_enforced():
    with pytest.raises(InputError, match="more than the limit of 2"):
        check_points(POINTS, "object.points", 2)


def test_wrong_shape_is_refused():
    with pytest.raises(InputError, match=r"shape \[3, 2\]"):
        check_points(np.zeros((3, 2)), "object.points", 10)


def test_unknown_file_type_is_refused():
    with pytest.raises(InputError, match="neither a PLY nor a PCD"):
        read_cloud_file(b"OFF\n3 0 0\n", 10)


def test_pcd_of_only_nan_points_is_an_empty_cloud():
    from tests.api.test_cloud_files import pcd

    with pytest.raises(InputError, match="empty cloud"):
        read_cloud_file(pcd("ascii", b"nan nan nan\n", n=1), 10)
