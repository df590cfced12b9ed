"""PLY point clouds: ``format ascii``, ``binary_little_endian`` and ``binary_big_endian``.

The header names the elements and their properties::

    ply
    format binary_little_endian 1.0
    element vertex 120000
    property float x            char uchar short ushort int uint float double,
    property float y            or int8 uint8 int16 uint16 int32 uint32 float32 float64
    property float z
    property float intensity    optional (see delis.io.base.INTENSITY_NAMES)
    element face 0              other elements, before or after, are skipped
    property list uchar int vertex_indices
    end_header

The points are the ``vertex`` element's ``x y z``; the fourth column its intensity, else 0.
:func:`ply_bytes` makes a PLY of points with per-point colours and attributes (``delis view --ply``).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .base import header_lines, pick_intensity, read_bytes, scan_points

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER_LINES = 1000


def read_ply(path: str | os.PathLike) -> np.ndarray:
    """Read a ``.ply`` file -> points (N, 4) float32 ``x y z intensity``. Malformed: :class:`InputError`."""
    path = os.fspath(path)
    return parse_ply(read_bytes(path), path)


def looks_like_ply(data: bytes) -> bool:
    return data[:4] in (b"ply\n", b"ply\r")


def parse_ply(data: bytes, path: str = "<stdin>") -> np.ndarray:
    """The vertices of a PLY file's bytes: (N, 4) float32, see the module docstring."""
    fmt, elements, body = _header(data, path)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputError("PLY has no vertex element", path)
    vi = names.index("vertex")
    _, n, props = elements[vi]
    pnames = [p[0] for p in props]
    lower = {p.lower(): p for p in pnames}
    for axis in "xyz":
        if axis not in lower:
            raise InputError(f"PLY vertex element has no {axis} property", path)
    if any(p[1] == "list" for p in props):
        raise InputError("PLY vertex element has a list property; delis reads point clouds (x y z per vertex)", path)
    inten = pick_intensity(pnames)
    if fmt is None:
        col = _ascii_vertices(body, elements, vi, path)
    else:
        col = _binary_vertices(body, elements, vi, fmt, path)
    return scan_points(col[lower["x"]], col[lower["y"]], col[lower["z"]], None if inten is None else col[inten],
                       path)


def _header(data: bytes, path: str):
    if not looks_like_ply(data):
        raise InputError("not a PLY file (it does not start with 'ply')", path)
    fmt = "missing"
    elements: list = []  # (name, count, [(prop, type) | (prop, "list", count type, item type)])
    for lineno, line, pos in header_lines(data, path, "PLY", "end_header", _MAX_HEADER_LINES):
        f = line.split()
        if lineno == 1 or not f or f[0] in ("comment", "obj_info"):
            continue
        if f[0] == "end_header":
            if fmt == "missing":
                raise InputError("PLY header has no format line", path)
            return fmt, elements, data[pos:]
        if f[0] == "format":
            if len(f) != 3 or f[1] not in _FORMATS:
                raise InputError(f"PLY header line {lineno}: format {' '.join(f[1:])!r} is not ascii, "
                                 "binary_little_endian or binary_big_endian", path)
            fmt = _FORMATS[f[1]]
        elif f[0] == "element":
            if len(f) != 3 or not f[2].isdigit():
                raise InputError(f"PLY header line {lineno}: expected 'element NAME COUNT', got {line[:40]!r}",
                                 path)
            elements.append((f[1], int(f[2]), []))
        elif f[0] == "property":
            if not elements:
                raise InputError(f"PLY header line {lineno}: a property before any element", path)
            if len(f) == 5 and f[1] == "list" and f[2] in _TYPES and f[3] in _TYPES:
                elements[-1][2].append((f[4], "list", _TYPES[f[2]], _TYPES[f[3]]))
            elif len(f) == 3 and f[1] in _TYPES:
                elements[-1][2].append((f[2], _TYPES[f[1]]))
            else:
                raise InputError(f"PLY header line {lineno}: property {' '.join(f[1:])[:40]!r} has no known type",
                                 path)
        else:
            raise InputError(f"PLY header line {lineno}: unknown keyword {f[0][:20]!r}", path)
    raise AssertionError("header_lines raises before it runs out")  # pragma: no cover


def _ascii_vertices(body: bytes, elements, vi: int, path: str) -> dict[str, np.ndarray]:
    from .pcd import ascii_lines, parse_text_rows

    lines = ascii_lines(body, "PLY", path)
    skip = sum(e[1] for e in elements[:vi])  # one line per element instance
    name, n, props = elements[vi]
    if len(lines) < skip + n:
        raise InputError(f"PLY ASCII data is truncated: {len(lines)} lines, the header needs at least {skip + n}",
                         path)
    rows = parse_text_rows(lines[skip:skip + n], len(props), "PLY vertex", path)
    return {p[0]: rows[:, k] for k, p in enumerate(props)}


def _binary_vertices(body: bytes, elements, vi: int, endian: str, path: str) -> dict[str, np.ndarray]:
    off = 0
    for name, n, props in elements[:vi]:
        off = _skip_element(body, off, name, n, props, endian, path)
    _, n, props = elements[vi]
    dt = np.dtype([(f"p{k}", endian + p[1]) for k, p in enumerate(props)])
    if len(body) - off < n * dt.itemsize:
        raise InputError(f"PLY binary data is truncated: {n} vertices of {dt.itemsize} bytes need "
                         f"{n * dt.itemsize}, {max(len(body) - off, 0)} are there", path)
    arr = np.frombuffer(body, dtype=dt, count=n, offset=off)
    return {p[0]: arr[f"p{k}"] for k, p in enumerate(props)}


def _skip_element(body: bytes, off: int, name: str, n: int, props, endian: str, path: str) -> int:
    """Offset past ``n`` instances of an element that comes before the vertices."""
    if not any(p[1] == "list" for p in props):
        size = sum(np.dtype(p[1]).itemsize for p in props)
        if len(body) - off < n * size:
            raise InputError(f"PLY binary data is truncated inside element {name!r}", path)
        return off + n * size
    for _ in range(n):  # lists: each instance has its own length
        for p in props:
            if p[1] != "list":
                off += np.dtype(p[1]).itemsize
                continue
            ct = np.dtype(endian + p[2])
            if len(body) - off < ct.itemsize:
                raise InputError(f"PLY binary data is truncated inside element {name!r}", path)
            count = int(np.frombuffer(body, dtype=ct, count=1, offset=off)[0])
            if count < 0:
                raise InputError(f"PLY element {name!r} has a list of negative length", path)
            off += ct.itemsize + count * np.dtype(p[3]).itemsize
        if off > len(body):
            raise InputError(f"PLY binary data is truncated inside element {name!r}", path)
    return off


def ply_bytes(points: np.ndarray, colors: np.ndarray | None = None,
              attributes: dict[str, np.ndarray] | None = None, comments: tuple[str, ...] = ()) -> bytes:
    """The bytes of a binary little-endian PLY of ``points`` (N, >=3).

    colors: (N, 3) uint8 red green blue, or None. attributes: extra per-point (N,) properties
    (float32, or int32 for integer arrays), e.g. ``cluster`` and ``score``; CloudCompare,
    MeshLab and Open3D show them as scalar fields. :func:`delis.io.writers.write_ply` puts the
    bytes in place atomically.
    """
    pts = np.asarray(points)
    n = len(pts)
    cols = [("x", "<f4", pts[:, 0]), ("y", "<f4", pts[:, 1]), ("z", "<f4", pts[:, 2])]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint8)
        cols += [("red", "u1", c[:, 0]), ("green", "u1", c[:, 1]), ("blue", "u1", c[:, 2])]
    for name, v in (attributes or {}).items():
        v = np.asarray(v)
        cols.append((name, "<i4" if v.dtype.kind in "iub" else "<f4", v))
    dt = np.dtype([(c[0], c[1]) for c in cols])
    arr = np.empty(n, dtype=dt)
    for name, _, v in cols:
        arr[name] = v
    ply_type = {"<f4": "float", "u1": "uchar", "<i4": "int"}
    head = ["ply", "format binary_little_endian 1.0", *(f"comment {c}" for c in comments),
            f"element vertex {n}", *(f"property {ply_type[c[1]]} {c[0]}" for c in cols), "end_header"]
    return ("\n".join(head) + "\n").encode("ascii") + arr.tobytes()
