"""Cloud decoding: base64 float32, JSON arrays, PLY, PCD and .npy files (known points, known errors),
and an upload read back by id."""
from __future__ import annotations

import base64
import io

import numpy as np
import pytest

from api.clouds import check_points, decode_b64_points, read_cloud_file, read_npy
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
    with pytest.raises(InputError, match="neither a PLY, a PCD nor a .npy"):
        read_cloud_file(b"OFF\n3 0 0\n", 10)


def test_pcd_of_only_nan_points_is_an_empty_cloud():
    from tests.api.test_cloud_files import pcd

    with pytest.raises(InputError, match="empty cloud"):
        read_cloud_file(pcd("ascii", b"nan nan nan\n", n=1), 10)


def npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


@pytest.mark.parametrize("dtype", ["<f4", ">f8", "<i2"])
def test_npy_n_by_3_of_any_numeric_dtype(dtype):
    np.testing.assert_array_equal(read_cloud_file(npy(POINTS.astype(dtype)), 10), POINTS.astype(dtype).astype(float))


def test_npy_structured_xyz_fields():
    table = np.zeros(3, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")])
    for i, a in enumerate("xyz"):
        table[a] = POINTS[:, i]
    np.testing.assert_allclose(read_npy(npy(table)), POINTS, rtol=1e-6)


@pytest.mark.parametrize("data, message", [
    (npy(np.zeros((4, 2))), r"shape \[4, 2\], expected N×3"),
    (npy(np.array(["a", "b", "c"])), "not numeric"),
    (npy(np.zeros(3, dtype=[("a", "<f4")])), "no x, y, z"),
    (npy(np.zeros((0, 3))), "empty cloud"),
    (npy(POINTS)[:70], "not a readable .npy"),
])
def test_bad_npy_names_the_file(data, message):
    with pytest.raises(InputError, match=message) as err:
        read_cloud_file(data, 10)
    assert err.value.field == "file"


def test_pickled_npy_is_refused_not_loaded():
    with pytest.raises(InputError, match="not a readable .npy"):
        read_npy(npy_pickled())


def npy_pickled() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    return buf.getvalue()


def test_uploaded_cloud_reads_back_as_stored(client):
    up = client.post("/v1/clouds", files={"file": ("c.npy", npy(POINTS))})
    assert up.status_code == 201, up.text
    back = client.get(f"/v1/clouds/{up.json()['cloud_id']}")
    assert back.status_code == 200
    body = back.json()
    assert body["points"] == 3 and 0 < body["expires_in"] <= 24 * 3600
    np.testing.assert_array_equal(decode_b64_points(body["points_b64"], "p", 10), POINTS.astype(np.float32))


def test_unknown_cloud_is_404_saying_upload_again(client):
    response = client.get("/v1/clouds/" + "0" * 32)
    assert response.status_code == 404
    assert "upload the file again" in response.json()["detail"]
