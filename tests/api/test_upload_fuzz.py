"""Fuzzing ``POST /v1/clouds`` with hypothesis: valid PLY/PCD files round-trip exactly, and
mutated files or generated headers are answered 201 or 4xx, never 500.

A 201 must hold what the file holds. Generated files carry their own answer (the points the
file was written from). For a mutated file the answer comes from another reader: plyfile's
complete ``PlyData.read`` for PLY (the service reads only up to the vertex element, so a later
element plyfile cannot parse is fine), open3d's PCD reader for PCD (which drops NaN points as
the service does). Derandomized with a fixed number of examples so CI time stays a few
seconds; ``FUZZ_EXAMPLES=3000`` runs a longer, random campaign (it passed 3,000 of each before
this was committed). A case that fails is added to ``CORPUS`` in test_cloud_files.py.
"""
from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import open3d as o3d
import plyfile
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from api.app import create_app
from graspdb.settings import Settings
from workers.payloads import get_array

MAX_POINTS = 500
CAMPAIGN = os.environ.get("FUZZ_EXAMPLES")
FUZZ = settings(max_examples=int(CAMPAIGN or 100), derandomize=not CAMPAIGN, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

PLY_TYPES = {"float": "f4", "double": "f8", "int": "i4", "short": "i2", "uchar": "u1"}
PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 4): "i4", ("U", 1): "u1"}


@pytest.fixture(scope="module")
def upload(tmp_path_factory):
    """``upload(data)`` → (status, stored points or None), through the real app and Redis."""
    from graspdb.embedded_redis import EmbeddedRedis

    server = EmbeddedRedis(tmp_path_factory.mktemp("fuzz-redis"), fsync="everysec").start()
    # The upload route needs no store; an empty directory keeps this test off the store build.
    app = create_app(Settings(redis_url=server.url, store=tmp_path_factory.mktemp("no-store"),
                              max_points=MAX_POINTS))
    client = TestClient(app)

    def send(data: bytes):
        response = client.post("/v1/clouds", files={"file": ("cloud", data, "application/octet-stream")})
        if response.status_code != 201:
            return response.status_code, response.json()
        body = response.json()
        points = get_array(app.state.ctx.redis, body["cloud_id"])
        assert body["points"] == len(points)
        return 201, points

    yield send
    client.close()
    server.stop()


# -- writers -----------------------------------------------------------------------------------

coordinates = st.floats(-100, 100, allow_nan=False, width=32)
clouds = st.integers(1, 40).flatmap(
    lambda n: st.lists(st.tuples(coordinates, coordinates, coordinates), min_size=n, max_size=n)
).map(lambda rows: np.array(rows, dtype=np.float32))
extra = st.lists(st.sampled_from(sorted(PLY_TYPES)), max_size=3)


def write_ply(points: np.ndarray, fmt: str, extras: list[str], xyz_type: str, faces: int, crlf: bool) -> bytes:
    """A PLY file of ``points`` with extra vertex properties and a face element after it."""
    names = ["x", "y", "z"] + [f"extra{i}" for i in range(len(extras))]
    types = [xyz_type] * 3 + extras
    order = {"ascii": "=", "binary_little_endian": "<", "binary_big_endian": ">"}[fmt]
    header = ["ply", f"format {fmt} 1.0", "comment written by the fuzz test", f"element vertex {len(points)}"]
    header += [f"property {t} {n}" for t, n in zip(types, names)]
    header += [f"element face {faces}", "property list uchar int vertex_indices", "end_header"]
    table = np.zeros(len(points), dtype=[(n, order + PLY_TYPES[t]) for n, t in zip(names, types)])
    for i, axis in enumerate("xyz"):
        table[axis] = points[:, i]
    face_rows = [[3, 0, 0, 0]] * faces
    newline = "\r\n" if crlf else "\n"
    head = (newline.join(header) + newline).encode()
    if fmt == "ascii":
        rows = [" ".join(repr(v.item()) for v in row) for row in table] + [" ".join(map(str, f)) for f in face_rows]
        return head + (newline.join(rows) + newline).encode()
    faces_bin = b"".join(np.uint8(3).tobytes() + np.zeros(3, order + "i4").tobytes() for _ in face_rows)
    return head + table.tobytes() + faces_bin


def write_pcd(points: np.ndarray, mode: str, xyz_type: tuple[str, int], pad: bool, nan_rows: int) -> bytes:
    """A PCD file of ``points`` (then ``nan_rows`` NaN points, PCL's "no return") with an
    optional padding field."""
    names, types = ["x", "y", "z"], [xyz_type] * 3
    if pad:
        names, types = names + ["_", "rgb"], types + [("U", 1), ("F", 4)]
    rows = np.concatenate([points, np.full((nan_rows, 3), np.nan, np.float32)])
    table = np.zeros(len(rows), dtype=[(f"{n}{i}", "<" + PCD_TYPES[t]) for i, (n, t) in enumerate(zip(names, types))])
    for i in range(3):
        table[table.dtype.names[i]] = rows[:, i]
    header = ["# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7", f"FIELDS {' '.join(names)}",
              f"SIZE {' '.join(str(s) for _, s in types)}", f"TYPE {' '.join(t for t, _ in types)}",
              f"COUNT {' '.join('1' for _ in names)}", f"WIDTH {len(rows)}", "HEIGHT 1",
              "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(rows)}", f"DATA {mode}"]
    head = ("\n".join(header) + "\n").encode()
    if mode == "ascii":
        return head + "".join(" ".join(repr(v.item()) for v in row) + "\n" for row in table).encode()
    return head + table.tobytes()


def with_points(writer, points, *args) -> tuple[bytes, np.ndarray]:
    return writer(points, *args), points


ply_files = st.builds(with_points, st.just(write_ply), clouds, st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian"]),
                      extra, st.sampled_from(["float", "double"]), st.integers(0, 3), st.booleans())
pcd_files = st.builds(with_points, st.just(write_pcd), clouds, st.sampled_from(["ascii", "binary"]),
                      st.sampled_from([("F", 4), ("F", 8)]), st.booleans(), st.integers(0, 2))


# -- oracles -----------------------------------------------------------------------------------

def ply_oracle(data: bytes) -> np.ndarray | None:
    """plyfile's complete read of the vertex positions; None when only a later element fails.

    An ascii body is decoded leniently as the service does: plyfile's own decoder reads ahead,
    so a stray byte in a face row would fail the vertex rows before it.
    """
    try:
        try:
            ply = plyfile.PlyData.read(io.BytesIO(data))
        except UnicodeDecodeError:
            ply = plyfile.PlyData.read(io.StringIO(data.decode("ascii", errors="replace"), newline=""))
    except plyfile.PlyElementParseError as exc:
        names = [e.name for e in plyfile.PlyData._parse_header(io.BytesIO(data)).elements]
        assert names.index(exc.element.name) > names.index("vertex"), f"the service read past {exc}"
        return None
    return np.stack([ply["vertex"][a].astype(np.float64) for a in "xyz"], axis=1)


def pcd_oracle(data: bytes) -> np.ndarray:
    """open3d's read of the PCD file, NaN points dropped (open3d decodes float32 coordinates
    only: it reads a binary ``F 8`` file as zeros, so mutations are made of F 4 files)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cloud.pcd"
        path.write_bytes(data)
        return np.asarray(o3d.io.read_point_cloud(str(path), remove_nan_points=True).points)


def assert_answer(status: int, answer, data: bytes) -> None:
    """201 with the oracle's points, or a 4xx naming what is wrong."""
    assert status == 201 or 400 <= status < 500, (status, answer)
    if status != 201:
        assert answer["detail"][0]["loc"] == ["body", "file"] and answer["detail"][0]["msg"], answer
        return
    expected = ply_oracle(data) if data.lstrip().startswith(b"ply") else pcd_oracle(data)
    if expected is not None:
        np.testing.assert_array_equal(answer, expected.astype(np.float32))


# -- mutations ---------------------------------------------------------------------------------

@st.composite
def mutated(draw, files):
    """A valid file with 1-4 byte-level or line-level edits."""
    data = bytearray(draw(files)[0])
    for _ in range(draw(st.integers(1, 4))):
        edit = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "line", "token"]))
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        if edit == "flip" and data:
            data[at] = draw(st.integers(0, 255))
        elif edit == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif edit == "delete":
            del data[at: at + draw(st.integers(1, 16))]
        elif edit == "truncate":
            del data[at:]
        else:
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, min(len(lines), 14) - 1))
            if edit == "line":
                op = draw(st.sampled_from(["drop", "duplicate", "swap"]))
                if op == "drop":
                    del lines[i]
                elif op == "duplicate":
                    lines.insert(i, lines[i])
                elif i + 1 < len(lines):
                    lines[i], lines[i + 1] = lines[i + 1], lines[i]
            else:
                words = lines[i].split(b" ")
                j = draw(st.integers(0, len(words) - 1))
                words[j] = draw(st.sampled_from([b"", b"0", b"-1", b"x", b"nan", b"1e9", b"99999999999", b"list",
                                                 b"float", b"vertex", b"binary", b"ascii", b"F", b"_"]))
                if draw(st.booleans()):
                    del words[j]
                lines[i] = b" ".join(words)
            data = bytearray(b"\n".join(lines))
    return bytes(data)


@FUZZ
@given(file=st.one_of(ply_files, pcd_files))
def test_generated_file_round_trips_exactly(upload, file):
    data, points = file
    status, stored = upload(data)
    assert status == 201, stored
    np.testing.assert_array_equal(stored, points)


@FUZZ
@given(data=mutated(st.one_of(ply_files, pcd_files.filter(lambda f: b"SIZE 4 4 4" in f[0]))))
def test_mutated_file_is_201_with_its_points_or_4xx(upload, data):
    assert_answer(*upload(data), data)


ply_lines = st.one_of(
    st.just("format ascii 1.0"), st.just("format binary_little_endian 1.0"),
    st.builds(lambda n: f"element vertex {n}", st.one_of(st.integers(-2, 3), st.sampled_from(["", "n", "1.5"]))),
    st.builds(lambda t, n: f"property {t} {n}".strip(), st.sampled_from(["float", "list uchar float", "double", "", "q"]),
              st.sampled_from(["x", "y", "z", "", "w"])),
    st.sampled_from(["element", "element face 1", "comment hi", "property", "format", "obj_info x"]),
)
pcd_lines = st.builds(
    lambda key, words: f"{key} {' '.join(words)}".strip(),
    st.sampled_from(["VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "POINTS", "VIEWPOINT", "DATA"]),
    st.lists(st.sampled_from(["x", "y", "z", "_", "0", "1", "4", "8", "F", "U", "I", "-1", "ascii", "binary"]),
             max_size=5),
)


@FUZZ
@given(kind=st.sampled_from(["ply", "pcd"]), ply_header=st.lists(ply_lines, max_size=10),
       pcd_header=st.lists(pcd_lines, max_size=12), body=st.binary(max_size=64))
def test_generated_header_is_201_with_its_points_or_4xx(upload, kind, ply_header, pcd_header, body):
    if kind == "ply":
        data = ("\n".join(["ply", *ply_header, "end_header"]) + "\n").encode() + body
    else:
        data = ("\n".join(pcd_header) + "\n").encode() + body
    assert_answer(*upload(data), data)
