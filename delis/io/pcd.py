"""PCD point clouds (PCL's format, and the DELIS thesis's own): ``DATA ascii``, ``binary`` and
``binary_compressed``.

A PCD file is a text header, then the points::

    # .PCD v0.7 - Point Cloud Data file format
    VERSION 0.7
    FIELDS x y z intensity      names, any order; "_" pads
    SIZE 4 4 4 4                bytes per value: 1, 2, 4 or 8
    TYPE F F F F                I signed, U unsigned, F float
    COUNT 1 1 1 1               values per field (optional, default 1)
    WIDTH 120000
    HEIGHT 1                    WIDTH x HEIGHT = POINTS
    VIEWPOINT 0 0 0 1 0 0 0     (ignored: points are taken as they are, in the sensor frame)
    POINTS 120000
    DATA binary                 ascii | binary | binary_compressed

``binary`` holds the points one after another (little-endian, packed); ``binary_compressed``
holds two uint32 (compressed and uncompressed size) and then LZF data that expands to the
fields one after another (all x, then all y, ...). ``x y z`` are needed; the intensity is the
first field named as :data:`delis.io.base.INTENSITY_NAMES` lists, else 0.
"""

from __future__ import annotations

import io
import os
import struct

import numpy as np

from ..errors import InputError
from . import lzf
from .base import header_lines, pick_intensity, read_bytes, scan_points

_DTYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
           ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8"}
_MAX_HEADER_LINES = 1000


def read_pcd(path: str | os.PathLike) -> np.ndarray:
    """Read a ``.pcd`` file -> points (N, 4) float32 ``x y z intensity``. Malformed: :class:`InputError`."""
    path = os.fspath(path)
    return parse_pcd(read_bytes(path), path)


def looks_like_pcd(data: bytes) -> bool:
    head = data[:256].lstrip()
    return head.startswith((b"# .PCD", b"VERSION", b"FIELDS"))


def parse_pcd(data: bytes, path: str = "<stdin>") -> np.ndarray:
    """The points of a PCD file's bytes: (N, 4) float32, see the module docstring."""
    return parse_pcd_rings(data, path)[0]


def read_pcd_rings(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """A ``.pcd`` file -> (points (N, 4) float32, ring (N,) int32 or None); see :func:`parse_pcd_rings`."""
    path = os.fspath(path)
    return parse_pcd_rings(read_bytes(path), path)


def parse_pcd_rings(data: bytes, path: str = "<stdin>") -> tuple[np.ndarray, np.ndarray | None]:
    """The points of a PCD file's bytes and each point's ring (beam row), where the file gives it:
    a field named ``ring`` (Velodyne drivers write one), else the row of an organised cloud
    (``HEIGHT`` > 1, as an Ouster scan is written: one row per beam, point i in row i // WIDTH);
    None for an unorganised cloud without a ring field."""
    header, body = _header(data, path)
    fields = header.get("FIELDS")
    if not fields:
        raise InputError("PCD header has no FIELDS line", path)
    sizes = _ints(header, "SIZE", path)
    types = header.get("TYPE")
    counts = _ints(header, "COUNT", path) if "COUNT" in header else [1] * len(fields)
    if types is None:
        raise InputError("PCD header has no TYPE line", path)
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise InputError(f"PCD header has {len(fields)} FIELDS but {len(sizes)} SIZE, {len(types)} TYPE and "
                         f"{len(counts)} COUNT values", path)
    names = []
    formats = []
    for k, (name, size, typ, count) in enumerate(zip(fields, sizes, types, counts)):
        dt = _DTYPES.get((typ.upper(), size))
        if dt is None:
            raise InputError(f"PCD field {name!r} has TYPE {typ} with SIZE {size}, which PCD does not define", path)
        if count < 1:
            raise InputError(f"PCD field {name!r} has COUNT {count}", path)
        names.append(name if name != "_" and name not in names else f"_pad{k}")
        formats.append(np.dtype((dt, (count,))) if count > 1 else np.dtype(dt))
    lower = [n.lower() for n in names]
    for axis in "xyz":
        if axis not in lower:
            raise InputError(f"PCD has no {axis} field (FIELDS {' '.join(fields)})", path)
        if counts[lower.index(axis)] != 1:
            raise InputError(f"PCD field {axis} has COUNT {counts[lower.index(axis)]}, expected 1", path)
    n = _n_points(header, path)
    rec = np.dtype({"names": names, "formats": formats})
    mode = header["DATA"][0].lower() if header["DATA"] else ""
    if mode == "ascii":
        cols = _ascii(body, n, counts, path)
        col = {nm: cols[:, sum(counts[:k])] for k, nm in enumerate(names)}
    elif mode == "binary":
        need = n * rec.itemsize
        if len(body) < need:
            raise InputError(f"PCD binary data is truncated: {len(body)} bytes, {n} points of {rec.itemsize} bytes "
                             f"need {need}", path)
        arr = np.frombuffer(body, dtype=rec, count=n)
        col = {nm: arr[nm] if arr[nm].ndim == 1 else arr[nm][:, 0] for nm in names}
    elif mode == "binary_compressed":
        if len(body) < 8:
            raise InputError("PCD binary_compressed data is truncated (no size words)", path)
        csize, usize = struct.unpack("<II", body[:8])
        if usize != n * rec.itemsize:
            raise InputError(f"PCD binary_compressed data expands to {usize} bytes, but {n} points of "
                             f"{rec.itemsize} bytes need {n * rec.itemsize}", path)
        if len(body) - 8 < csize:
            raise InputError(f"PCD binary_compressed data is truncated: {len(body) - 8} of {csize} bytes", path)
        raw = lzf.decompress(body[8:8 + csize], usize, path)
        col, off = {}, 0
        for nm, fmt in zip(names, formats):
            nbytes = n * fmt.itemsize
            a = np.frombuffer(raw, dtype=fmt.base, count=n * max(1, fmt.itemsize // fmt.base.itemsize), offset=off)
            col[nm] = a.reshape(n, -1)[:, 0]
            off += nbytes
    else:
        raise InputError(f"PCD DATA is {' '.join(header['DATA'])!r}, expected ascii, binary or binary_compressed",
                         path)
    by_lower = {nm.lower(): nm for nm in names}
    inten = pick_intensity(names)
    pts = scan_points(col[by_lower["x"]], col[by_lower["y"]], col[by_lower["z"]],
                      None if inten is None else col[inten], path)
    ring = None
    if "ring" in by_lower:
        ring = np.asarray(col[by_lower["ring"]]).astype(np.int32)
    elif "HEIGHT" in header and _ints(header, "HEIGHT", path)[:1] not in ([], [1]) and "WIDTH" in header:
        w = _ints(header, "WIDTH", path)[0]
        if w > 0 and w * _ints(header, "HEIGHT", path)[0] == n:
            ring = (np.arange(n) // w).astype(np.int32)
    return pts, ring


def _header(data: bytes, path: str) -> tuple[dict[str, list[str]], bytes]:
    header: dict[str, list[str]] = {}
    for _lineno, line, pos in header_lines(data, path, "PCD", "its DATA line", _MAX_HEADER_LINES):
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        key = key.upper()
        header[key] = vals
        if key == "DATA":
            return header, data[pos:]
    raise AssertionError("header_lines raises before it runs out")  # pragma: no cover


def _ints(header: dict, key: str, path: str) -> list[int]:
    vals = header.get(key)
    if vals is None:
        raise InputError(f"PCD header has no {key} line", path)
    try:
        return [int(v) for v in vals]
    except ValueError:
        raise InputError(f"PCD {key} holds a value that is not an integer: {' '.join(vals)[:40]!r}", path) from None


def _n_points(header: dict, path: str) -> int:
    wh = None
    if "WIDTH" in header and "HEIGHT" in header:
        w, h = _ints(header, "WIDTH", path)[:1], _ints(header, "HEIGHT", path)[:1]
        if w and h:
            wh = w[0] * h[0]
    if "POINTS" in header:
        pts = _ints(header, "POINTS", path)
        if len(pts) != 1 or pts[0] < 0:
            raise InputError(f"PCD POINTS is {' '.join(header['POINTS'])!r}", path)
        if wh is not None and wh != pts[0]:
            raise InputError(f"PCD WIDTH x HEIGHT is {wh} but POINTS is {pts[0]}", path)
        return pts[0]
    if wh is None or wh < 0:
        raise InputError("PCD header has neither POINTS nor WIDTH and HEIGHT", path)
    return wh


def ascii_lines(body: bytes, kind: str, path: str) -> list[str]:
    """The non-blank lines of an ASCII data section (PCD, PLY); a byte that is not text is an
    :class:`InputError` naming its offset after the header."""
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as e:
        raise InputError(f"{kind} ASCII data holds a byte that is not text (offset {e.start} after the header)",
                         path) from None
    return [ln for ln in text.splitlines() if ln.strip()]


def _ascii(body: bytes, n: int, counts: list[int], path: str) -> np.ndarray:
    """(n, sum(counts)) float64 of an ASCII body, one point a line."""
    per = sum(counts)
    lines = ascii_lines(body, "PCD", path)
    if len(lines) < n:
        raise InputError(f"PCD ASCII data is truncated: {len(lines)} lines for {n} points", path)
    return parse_text_rows(lines[:n], per, "PCD ASCII point", path)


def parse_text_rows(lines: list[str], per: int, what: str, path: str) -> np.ndarray:
    """(len(lines), per) float64 of whitespace-separated numbers, ``per`` on every line.

    A line with another count, or a value that is not a number, is an :class:`InputError`
    naming ``what`` and the line's number (from 1).
    """
    if not lines:
        return np.zeros((0, per))
    try:  # numpy's C parser: fast, and strict about the column count
        out = np.loadtxt(io.StringIO("\n".join(lines)), dtype=np.float64, comments=None, ndmin=2)
        if out.shape == (len(lines), per):
            return out
    except ValueError:
        pass  # find the line and say what is wrong with it
    rows = [ln.split() for ln in lines]
    for k, r in enumerate(rows):
        if len(r) != per:
            raise InputError(f"{what} {k + 1}: {len(r)} values, expected {per}", path)
    try:
        return np.array(rows, dtype=np.float64).reshape(len(rows), per)
    except ValueError:
        for k, r in enumerate(rows):
            try:
                [float(v) for v in r]
            except ValueError:
                raise InputError(f"{what} {k + 1} holds a value that is not a number: {' '.join(r)[:40]!r}",
                                 path) from None
        raise  # pragma: no cover - every line parsed on its own
