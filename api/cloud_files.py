"""PLY and PCD point-cloud files: the vertex positions, or an InputError that says what is wrong.

Both readers bound their work by what the file holds before they allocate: a header declaring
more points than ``max_points``, or more rows than its body has bytes for, is refused without
reading the body. PLY is parsed by ``plyfile`` (two private helpers, which pins its major
version: ``PlyData._parse_header`` and ``PlyElement._read``); PCD is parsed here
(``binary_compressed`` is refused with advice). Positions are float32 (n, 3), in the file's
units (metres on the wire). Why these choices, and why not ``pypcd4``:
docs/methods/api.md "PLY and PCD uploads".
"""
from __future__ import annotations

import io

import numpy as np
import plyfile

from models_store.errors import InputError

# -- PLY -------------------------------------------------------------------------------------

_PLY_ORDER = {"ascii": "=", "binary_little_endian": "<", "binary_big_endian": ">"}


def _ply_header(stream: io.BytesIO, field: str) -> plyfile.PlyData:
    """The header (elements with counts and properties, no data); the stream left at the body."""
    try:
        return plyfile.PlyData._parse_header(stream)
    except plyfile.PlyHeaderParseError as exc:
        raise InputError(field, f"PLY header {exc}") from None
    except UnicodeDecodeError:
        raise InputError(field, "PLY header is not ASCII text") from None
    except ValueError as exc:  # PlyElement: "two properties with same name"
        raise InputError(field, f"PLY header: {exc}") from None


def _min_row_bytes(element: plyfile.PlyElement, text: bool) -> int:
    """The fewest bytes one row of ``element`` can take in the body (ascii: a digit and a space
    per value; binary: each scalar, and each list's length)."""
    if text:
        return 2 * len(element.properties)
    return sum(
        np.dtype(p.list_dtype()[0]).itemsize if isinstance(p, plyfile.PlyListProperty) else np.dtype(p.dtype()).itemsize
        for p in element.properties
    )


def _check_ply_counts(ply: plyfile.PlyData, body_bytes: int, max_points: int, field: str) -> plyfile.PlyElement:
    """The vertex element, after checking every element up to it fits the body."""
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise InputError(field, "PLY file has no 'vertex' element")
    vertex = ply["vertex"]
    props = {p.name: p for p in vertex.properties}
    missing = [a for a in "xyz" if a not in props]
    if missing:
        raise InputError(field, f"PLY vertex element lacks propert{'y' if len(missing) == 1 else 'ies'} "
                                f"{', '.join(missing)}")
    lists = [a for a in "xyz" if isinstance(props[a], plyfile.PlyListProperty)]
    if lists:
        raise InputError(field, f"PLY vertex property {lists[0]} is a list, not a number")
    if vertex.count > max_points:
        raise InputError(field, f"PLY declares {vertex.count} vertices, more than the limit of {max_points}")
    needed = 0
    for element in ply.elements[: names.index("vertex") + 1]:
        if element.count < 0:
            raise InputError(field, f"PLY element {element.name!r} has a negative count {element.count}")
        if not element.properties:
            raise InputError(field, f"PLY element {element.name!r} has no properties")
        needed += element.count * _min_row_bytes(element, ply.text)
    if needed > body_bytes:
        raise InputError(field, f"PLY declares {vertex.count} vertices but the file is truncated "
                                f"({body_bytes} bytes after the header)")
    return vertex


def read_ply(data: bytes, max_points: int, field: str = "file") -> np.ndarray:
    """Vertex positions of a PLY file (ascii, binary little- or big-endian).

    Parameters
    ----------
    data : bytes
        The whole file.
    max_points : int
        Most vertices accepted (checked before the body is read).
    field : str
        Named in errors.

    Returns
    -------
    (n, 3) float64
        x, y, z of the ``vertex`` element, in the file's units and frame; elements after it
        (faces) are not read.
    """
    stream = io.BytesIO(data)
    ply = _ply_header(stream, field)
    vertex = _check_ply_counts(ply, len(data) - stream.tell(), max_points, field)
    text_stream = io.TextIOWrapper(stream, "ascii", errors="replace") if ply.text else stream
    try:
        for element in ply.elements:
            if element is vertex and not ply.text and not any(
                    isinstance(p, plyfile.PlyListProperty) for p in element.properties):
                table = np.frombuffer(data, element.dtype(ply.byte_order), vertex.count, stream.tell())
                break
            element._read(text_stream, ply.text, ply.byte_order, mmap=False)
            if element is vertex:
                table = element.data
                break
    except plyfile.PlyElementParseError as exc:
        raise InputError(field, f"PLY body: {exc}") from None
    except ValueError as exc:  # frombuffer: fewer bytes than the rows need
        raise InputError(field, f"PLY body of {vertex.count} vertices is truncated ({exc})") from None
    return np.stack([table[a].astype(np.float64) for a in "xyz"], axis=1)


# -- PCD -------------------------------------------------------------------------------------

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PCD_REQUIRED = ("FIELDS", "SIZE", "TYPE", "POINTS", "DATA")
_PCD_KEYS = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA"}
_PCD_MAX_HEADER_LINES = 64  # the format has 11 entries; a "header" longer than this is not one


def _pcd_header(data: bytes, field: str) -> tuple[dict[str, list[str]], int]:
    """The header entries (upper-case keyword → words) and the offset of the body."""
    header: dict[str, list[str]] = {}
    pos = 0
    for _ in range(_PCD_MAX_HEADER_LINES):
        nl = data.find(b"\n", pos)
        if nl < 0:
            break
        raw = data[pos:nl].strip()
        pos = nl + 1
        if not raw or raw.startswith(b"#"):
            continue
        try:
            key, *words = raw.decode("ascii").split()
        except UnicodeDecodeError:
            raise InputError(field, f"PCD header line {raw[:40]!r} is not ASCII text") from None
        key = key.upper()
        if key not in _PCD_KEYS:
            raise InputError(field, f"PCD header line {raw[:40].decode()!r}: {key} is not a PCD header entry")
        if key in header:
            raise InputError(field, f"PCD header has {key} twice")
        header[key] = words
        if key == "DATA":
            return header, pos
    raise InputError(field, "not a PCD file (no DATA line ending the header)")


def _pcd_int(header: dict[str, list[str]], key: str, field: str) -> int:
    values = _pcd_ints(header, key, field, 0)
    if len(values) != 1:
        raise InputError(field, f"PCD {key} must be one number, got {' '.join(header[key])!r}")
    return values[0]


def _pcd_ints(header: dict[str, list[str]], key: str, field: str, minimum: int) -> list[int]:
    try:
        values = [int(w) for w in header[key]]
    except ValueError:
        raise InputError(field, f"PCD {key} {' '.join(header[key])!r} is not a list of integers") from None
    if any(v < minimum for v in values):
        raise InputError(field, f"PCD {key} values must be at least {minimum}, got {' '.join(header[key])}")
    return values


def _pcd_layout(header: dict[str, list[str]], max_points: int, field: str) -> tuple[np.dtype, int, str]:
    """The per-point dtype (little-endian, fields renamed to be unique), point count and DATA mode."""
    absent = [k for k in _PCD_REQUIRED if not header.get(k)]
    if absent:
        raise InputError(field, f"PCD header lacks {', '.join(absent)}")
    fields = header["FIELDS"]
    sizes = _pcd_ints(header, "SIZE", field, 1)
    types = [t.upper() for t in header["TYPE"]]
    counts = _pcd_ints(header, "COUNT", field, 1) if "COUNT" in header else [1] * len(fields)
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(fields):
            raise InputError(field, f"PCD {key} has {len(values)} entries for {len(fields)} FIELDS")
    named = [f for f in fields if f != "_"]  # PCL names padding fields "_", possibly several
    if len(set(named)) != len(named):
        raise InputError(field, f"PCD FIELDS names a field twice: {' '.join(fields)}")
    if not {"x", "y", "z"} <= set(fields):
        raise InputError(field, "PCD file has no x, y, z fields")
    codes = []
    for name, size, type_, count in zip(fields, sizes, types, counts):
        if (type_, size) not in _PCD_TYPES:
            raise InputError(field, f"PCD field {name}: TYPE {type_} with SIZE {size} is not a known type")
        if name in "xyz" and count != 1:
            raise InputError(field, f"PCD field {name} has COUNT {count}; a coordinate is one number")
        codes.append("<" + _PCD_TYPES[(type_, size)])
    dtype = np.dtype([(f"{name}#{i}" if name == "_" else name, code, (count,))
                      for i, (name, code, count) in enumerate(zip(fields, codes, counts))])
    n = _pcd_int(header, "POINTS", field)
    if "WIDTH" in header or "HEIGHT" in header:
        width, height = (_pcd_int(header, k, field) if k in header else 1 for k in ("WIDTH", "HEIGHT"))
        if width * height != n:
            raise InputError(field, f"PCD WIDTH × HEIGHT = {width} × {height} is not POINTS {n}")
    if n > max_points:
        raise InputError(field, f"PCD declares {n} points, more than the limit of {max_points}")
    return dtype, n, header["DATA"][0].lower()


def read_pcd(data: bytes, max_points: int, field: str = "file") -> np.ndarray:
    """x, y, z of a PCD file (DATA ascii or binary), NaN points (PCL's "no return") dropped.

    Parameters
    ----------
    data : bytes
        The whole file.
    max_points : int
        Most points accepted (checked before the body is read).
    field : str
        Named in errors.

    Returns
    -------
    (n, 3) float64
        The finite points, in the file's units and frame.

    ``binary_compressed`` (LZF) is refused with a message: saving as binary is one flag in PCL.
    """
    header, pos = _pcd_header(data, field)
    dtype, n, mode = _pcd_layout(header, max_points, field)
    if mode == "ascii":
        columns = sum(dtype[name].shape[0] for name in dtype.names)
        offsets = np.cumsum([0] + [dtype[name].shape[0] for name in dtype.names])
        rows = [r.split() for r in data[pos:].decode("ascii", errors="replace").splitlines() if r.strip()][:n]
        if len(rows) < n:
            raise InputError(field, f"PCD declares {n} points, found {len(rows)} rows")
        short = next((i for i, r in enumerate(rows) if len(r) < columns), None)
        if short is not None:
            raise InputError(field, f"PCD ascii row {short} has {len(rows[short])} numbers, {columns} declared")
        try:
            table = np.array([r[:columns] for r in rows], dtype=np.float64).reshape(n, columns)
        except ValueError:
            raise InputError(field, "PCD ascii rows are not all numbers") from None
        xyz = table[:, [offsets[dtype.names.index(a)] for a in "xyz"]]
    elif mode == "binary":
        if len(data) - pos < n * dtype.itemsize:
            raise InputError(field, f"PCD declares {n} points of {dtype.itemsize} bytes but the body has "
                                    f"{len(data) - pos} bytes (truncated)")
        table = np.frombuffer(data, dtype=dtype, count=n, offset=pos)
        xyz = np.stack([table[a][:, 0].astype(np.float64) for a in "xyz"], axis=1)
    else:
        raise InputError(field, f"PCD DATA {mode!r} not supported; save the cloud as ascii or binary")
    return xyz[np.isfinite(xyz).all(axis=1)]
