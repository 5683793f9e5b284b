"""PLY and PCD files: known points, and every malformed header or body a named InputError.

The crafted cases of issue 11 (each answered 500 before plyfile and the hardened PCD reader)
are pinned here; tests/api/test_upload_fuzz.py drives the same readers with hypothesis, and the
cases it found are added to CORPUS.
"""
from __future__ import annotations

import numpy as np
import pytest

from api.cloud_files import read_pcd, read_ply
from models_store.errors import InputError

POINTS = np.array([[0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [1.5, 2.5, -3.5]])


def ply_header(fmt: str, n: int, props: str = "property float x\nproperty float y\nproperty float z\n") -> bytes:
    return f"ply\nformat {fmt} 1.0\ncomment test\nelement vertex {n}\n{props}element face 1\nproperty list uchar int vertex_indices\nend_header\n".encode()


def test_ply_ascii():
    rows = "".join(f"{x} {y} {z}\n" for x, y, z in POINTS) + "3 0 1 2\n"
    np.testing.assert_allclose(read_ply(ply_header("ascii", 3) + rows.encode(), 10), POINTS)


@pytest.mark.parametrize("fmt, order", [("binary_little_endian", "<"), ("binary_big_endian", ">")])
def test_ply_binary_with_extra_vertex_property(fmt, order):
    props = "property double x\nproperty double y\nproperty double z\nproperty uchar red\n"
    dtype = np.dtype([("x", order + "f8"), ("y", order + "f8"), ("z", order + "f8"), ("red", "u1")])
    table = np.zeros(3, dtype=dtype)
    table["x"], table["y"], table["z"], table["red"] = POINTS[:, 0], POINTS[:, 1], POINTS[:, 2], 7
    data = ply_header(fmt, 3, props) + table.tobytes() + b"\x03" + np.array([0, 1, 2], order + "i4").tobytes()
    np.testing.assert_array_equal(read_ply(data, 10), POINTS)


def test_ply_truncated_is_refused():
    with pytest.raises(InputError, match="truncated"):
        read_ply(ply_header("binary_little_endian", 3) + b"\x00" * 20, 10)


def pcd(data_mode: str, body: bytes, fields="x y z", size="4 4 4", type_="F F F", n=3) -> bytes:
    return (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT 1 1 1\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data_mode}\n").encode() + body


def test_pcd_ascii_drops_nan_points():
    body = b"0 0 0\n0.1 -0.2 0.3\nnan nan nan\n"
    np.testing.assert_allclose(read_pcd(pcd("ascii", body), 10), POINTS[:2])


def test_pcd_binary():
    np.testing.assert_allclose(read_pcd(pcd("binary", POINTS.astype("<f4").tobytes()), 10), POINTS.astype(np.float32))


def test_pcd_binary_compressed_is_refused_with_advice():
    with pytest.raises(InputError, match="save the cloud as ascii or binary"):
        read_pcd(pcd("binary_compressed", b"\x00" * 16), 10)




XYZ = "property float x\nproperty float y\nproperty float z\n"


def ply(lines: str, body: bytes = b"0 0 0\n") -> bytes:
    return f"ply\n{lines}end_header\n".encode() + body


def pcd_lines(*lines: str, body: bytes = b"0 0 0\n") -> bytes:
    return ("\n".join(lines) + "\n").encode() + body


PCD_OK = ("VERSION 0.7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1", "WIDTH 1", "HEIGHT 1",
          "POINTS 1")

# Regression corpus: every case answered 500 once (issue 11's crafted cases first, then what
# the fuzz test found); each must be an InputError whose message says what is wrong.
CORPUS = [
    ("PLY vertex count missing", ply(f"format ascii 1.0\nelement vertex\n{XYZ}"), r'expected "element \{name\} \{count\}"'),
    ("PLY vertex count not a number", ply(f"format ascii 1.0\nelement vertex many\n{XYZ}"), "expected integer count"),
    ("PLY bare element line", ply(f"format ascii 1.0\nelement\n{XYZ}"), r'line 3: expected "element'),
    ("PLY format without its word", ply(f"format\nelement vertex 1\n{XYZ}"), r'line 2: expected "format'),
    ("PLY property without a name", ply(f"format ascii 1.0\nelement vertex 1\nproperty float\n{XYZ}"),
     "line 4: bad 'property' line"),
    ("PLY duplicated property", ply(f"format ascii 1.0\nelement vertex 1\n{XYZ}property float x\n", b"0 0 0 0\n"),
     "two properties with same name"),
    ("PLY negative count", ply(f"format ascii 1.0\nelement vertex -1\n{XYZ}"), "negative count"),
    ("PLY count beyond the limit", ply(f"format binary_little_endian 1.0\nelement vertex 99999999999\n{XYZ}"),
     "more than the limit"),
    ("PLY count beyond the body", ply(f"format binary_little_endian 1.0\nelement vertex 5\n{XYZ}", b"\0" * 12),
     "truncated"),
    ("PLY huge face count before the vertices",
     ply(f"format binary_little_endian 1.0\nelement face 999999999\nproperty list uchar int vertex_indices\n"
         f"element vertex 1\n{XYZ}", b"\0" * 12), "truncated"),
    ("PLY element without properties", ply(f"format ascii 1.0\nelement pad 99999999\nelement vertex 1\n{XYZ}"),
     "'pad' has no properties"),
    ("PLY coordinate that is a list", ply("format ascii 1.0\nelement vertex 1\nproperty list uchar float x\n"
                                          "property float y\nproperty float z\n", b"1 0 0 0\n"), "x is a list"),
    ("PLY without x", ply("format ascii 1.0\nelement vertex 1\nproperty float y\nproperty float z\n"), "lacks property x"),
    ("PLY without vertex element", ply(f"format ascii 1.0\nelement point 1\n{XYZ}"), "no 'vertex' element"),
    ("PLY non-ASCII header", ply(f"format ascii 1.0\ncomment caf\xe9\nelement vertex 1\n{XYZ}".replace("\xe9", "é")),
     "not ASCII"),
    ("PLY ascii row not a number", ply(f"format ascii 1.0\nelement vertex 1\n{XYZ}", b"0 zero 0\n"), "malformed input"),
    ("PLY ascii row short", ply(f"format ascii 1.0\nelement vertex 2\n{XYZ}", b"0 0 0\n0  0 \n"), "row 1: property 'z': early end-of-line"),
    ("PLY unknown property type", ply(f"format ascii 1.0\nelement vertex 1\nproperty quad x\n{XYZ[15:]}"),
     "line 4: field type 'quad' not in"),
    ("PLY no end_header", b"ply\nformat ascii 1.0\nelement vertex 1\n" + XYZ.encode(), "early end-of-file"),
    ("PCD COUNT 0", pcd_lines(*PCD_OK[:4], "COUNT 0 1 1", *PCD_OK[5:], "DATA ascii"), "COUNT values must be at least 1"),
    ("PCD SIZE shorter than FIELDS", pcd_lines(*PCD_OK[:2], "SIZE 4 4", *PCD_OK[3:], "DATA ascii"),
     "SIZE has 2 entries for 3 FIELDS"),
    ("PCD TYPE longer than FIELDS", pcd_lines(*PCD_OK[:3], "TYPE F F F F", *PCD_OK[4:], "DATA ascii"),
     "TYPE has 4 entries for 3 FIELDS"),
    ("PCD SIZE not numbers", pcd_lines(*PCD_OK[:2], "SIZE four 4 4", *PCD_OK[3:], "DATA ascii"),
     "SIZE 'four 4 4' is not a list of integers"),
    ("PCD duplicated field", pcd_lines("FIELDS x y x", *PCD_OK[2:], "DATA ascii"), "names a field twice"),
    ("PCD coordinate with COUNT 3", pcd_lines(*PCD_OK[:4], "COUNT 3 1 1", *PCD_OK[5:], "DATA binary", body=b"\0" * 20),
     "field x has COUNT 3"),
    ("PCD unknown type", pcd_lines(*PCD_OK[:3], "TYPE F F Q", *PCD_OK[4:], "DATA ascii"), "TYPE Q with SIZE 4"),
    ("PCD float of 2 bytes", pcd_lines(*PCD_OK[:2], "SIZE 4 4 2", *PCD_OK[3:], "DATA binary"), "TYPE F with SIZE 2"),
    ("PCD POINTS missing", pcd_lines(*PCD_OK[:7], "DATA ascii"), "lacks POINTS"),
    ("PCD POINTS not a number", pcd_lines(*PCD_OK[:7], "POINTS lots", "DATA ascii"), "POINTS 'lots'"),
    ("PCD WIDTH x HEIGHT not POINTS", pcd_lines(*PCD_OK[:7], "POINTS 2", "DATA ascii", body=b"0 0 0\n1 1 1\n"),
     "WIDTH × HEIGHT = 1 × 1 is not POINTS 2"),
    ("PCD HEIGHT without value", pcd_lines(*PCD_OK[:6], "HEIGHT", "POINTS 1", "DATA ascii"), "HEIGHT must be one number"),
    ("PCD garbled entry name", pcd_lines(*PCD_OK[:4], "COUNT\x0eu 1 1 1", *PCD_OK[5:], "DATA ascii"),
     "is not a PCD header entry"),
    ("PCD non-ASCII header", pcd_lines(*PCD_OK[:4], "COUNT\xcc 1 1 1", *PCD_OK[5:], "DATA ascii").replace(b"\xc3\x8c", b"\xcc"),
     "is not ASCII"),
    ("PCD POINTS beyond the limit", pcd_lines(*PCD_OK[:5], "POINTS 99999999999", "DATA binary"), "more than the limit"),
    ("PCD entry twice", pcd_lines(*PCD_OK, "POINTS 1", "DATA ascii"), "POINTS twice"),
    ("PCD DATA without mode", pcd_lines(*PCD_OK, "DATA"), "lacks DATA"),
    ("PCD ascii row short", pcd_lines(*PCD_OK, "DATA ascii", body=b"0 0\n"), "row 0 has 2 numbers, 3 declared"),
    ("PCD ascii rows missing", pcd_lines(*PCD_OK[:5], "POINTS 2", "DATA ascii"), "declares 2 points, found 1 rows"),
    ("PCD ascii not numbers", pcd_lines(*PCD_OK, "DATA ascii", body=b"0 x 0\n"), "not all numbers"),
    ("PCD binary truncated", pcd_lines(*PCD_OK, "DATA binary", body=b"\0" * 11), "truncated"),
    ("PCD no DATA line", pcd_lines(*PCD_OK, body=b""), "no DATA line"),
    ("PCD body where the header goes on", pcd_lines(*PCD_OK), "'0 0 0': 0 is not a PCD header entry"),
]


@pytest.mark.parametrize("name, data, message", CORPUS, ids=[c[0] for c in CORPUS])
def test_malformed_file_is_an_input_error_naming_the_defect(name, data, message):
    reader = read_ply if data.startswith(b"ply") else read_pcd
    with pytest.raises(InputError, match=message) as err:
        reader(data, 1000)
    assert err.value.field == "file"


def test_ply_face_element_before_vertex_is_read_past():
    data = ply(f"format ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\nelement vertex 2\n{XYZ}",
               b"3 0 1 1\n0.5 0 0\n0 0.25 1\n")
    np.testing.assert_array_equal(read_ply(data, 10), [[0.5, 0, 0], [0, 0.25, 1]])


def test_ply_crlf_header_and_rows():
    data = ply(f"format ascii 1.0\nelement vertex 1\n{XYZ}", b"0.5 1 2\r\n").replace(b"\n", b"\r\n")
    np.testing.assert_array_equal(read_ply(data, 10), [[0.5, 1, 2]])


def test_pcd_padding_fields_may_repeat():
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("p1", "u1"), ("p2", "u1")])
    table = np.array([(1.0, 2.0, 3.0, 0, 0)], dtype=dtype)
    data = pcd_lines("FIELDS x y z _ _", "SIZE 4 4 4 1 1", "TYPE F F F U U", "COUNT 1 1 1 1 1", "POINTS 1",
                     "DATA binary", body=table.tobytes())
    np.testing.assert_array_equal(read_pcd(data, 10), [[1, 2, 3]])
