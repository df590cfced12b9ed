"""Output files: segment/classify npz, JSON Lines records, KITTI label files.

Every file is written to a temporary name in its own directory and renamed into place, so a
crash never leaves half a file; an existing file is replaced only when asked to.
"""

from __future__ import annotations

import io
import json
import os
import struct
import tempfile
import zipfile
import zlib

import numpy as np

from ..errors import OutputError, OutputExistsError


def check_writable(path: str | os.PathLike, overwrite: bool) -> None:
    """Raise :class:`OutputExistsError` when ``path`` exists and overwrite is off."""
    if not overwrite and os.path.exists(path):
        raise OutputExistsError("output exists; pass --overwrite to replace it, or --skip-existing to skip it", path)


def file_mode() -> int:
    """The mode a new file gets under the process umask (0o644 under umask 022), as ``open`` gives."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | os.PathLike, write, overwrite: bool = False, mode: str = "wb") -> None:
    """Write through ``write(fileobj)`` to a temp file beside ``path``, then rename it into place.

    The file gets the mode a plain ``open`` would give it under the umask (mkstemp's temp files
    are 0600, which would make outputs unreadable to the group and others).
    """
    path = os.fspath(path)
    check_writable(path, overwrite)
    d = os.path.dirname(path) or "."
    try:
        os.makedirs(d, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix="." + os.path.basename(path) + ".", suffix=".part")
    except OSError as e:
        raise OutputError(f"cannot write here: {e.strerror or e}"
                          + (f" ({e.filename})" if e.filename and os.fspath(e.filename) != d else ""), d) from None
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, mode) as f:
            write(f)
        if not overwrite and os.path.exists(path):  # appeared while we wrote
            raise OutputExistsError("output appeared while writing; not replaced", path)
        os.replace(tmp, path)
    except OSError as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise OutputError(f"cannot write: {e.strerror or e}", path) from None
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: Date stamped on every member of an npz we write (the zip format's earliest), so that the same
#: arrays give the same bytes whenever, and by whichever worker, they are written.
NPZ_DATE = (1980, 1, 1, 0, 0, 0)


def save_npz(f, arrays: dict) -> None:
    """``np.savez(f, **arrays)`` with fixed member dates and order: byte for byte reproducible.

    Uncompressed (ZIP_STORED), one ``<name>.npy`` per array in the order given, readable by
    ``np.load``. Object arrays are refused (``allow_pickle=False``). The bytes are those of
    :func:`save_npz_zipfile` (the zipfile module writing each member through ``np.save``'s format,
    tested), assembled here in one pass: zipfile writes a member's header twice and its data in
    chunks, which took some 2 ms of a scan's 60.
    """
    members = [(name + ".npy", np.asanyarray(value)) for name, value in arrays.items()]
    try:
        base = f.tell()  # zipfile's offsets count from the start of the file, not of the archive
    except (AttributeError, OSError):
        base = 0
    if not all(_plain_member(n, a) for n, a in members) or base + sum(a.nbytes for _, a in members) > 1 << 31:
        save_npz_zipfile(f, arrays)  # zip64 records, other header versions: zipfile knows them
        return
    offset, infos = base, []
    for name, a in members:
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(a))
        head, data = head.getvalue(), a.tobytes()
        info = _member_info(name)
        info.file_size = info.compress_size = len(head) + len(data)
        info.CRC = zlib.crc32(data, zlib.crc32(head))
        info.header_offset = offset
        local = info.FileHeader(True)  # with the zip64 extra, as ZipFile.open(..., force_zip64=True)
        f.write(local)
        f.write(head)
        f.write(data)
        offset += len(local) + info.file_size
        infos.append(info)
    central = b"".join(_central_record(info) for info in infos)
    f.write(central)
    f.write(struct.pack(zipfile.structEndArchive, zipfile.stringEndArchive, 0, 0, len(infos), len(infos),
                        len(central), offset, 0))


_CENTRAL = struct.Struct(zipfile.structCentralDir)


def _member_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=NPZ_DATE)
    info.compress_type = zipfile.ZIP_STORED
    info.external_attr = 0o600 << 16
    return info


def _plain_member(name: str, a: np.ndarray) -> bool:
    """Whether :func:`save_npz` assembles this member itself: an ASCII name, a C-ordered array of
    a plain dtype (no objects or fields), whose header fits the format's version 1.0, well under
    the zip64 limit (and the whole archive is too); anything else goes through the zipfile module."""
    return (name.isascii() and type(a) is np.ndarray and a.flags.c_contiguous and not a.dtype.hasobject
            and a.dtype.names is None and a.ndim < 64 and a.nbytes < 1 << 30)


def _central_record(info: zipfile.ZipInfo) -> bytes:
    """The central directory entry zipfile writes for a member under 4 GiB at an offset under 4 GiB."""
    dt = info.date_time
    dosdate = (dt[0] - 1980) << 9 | dt[1] << 5 | dt[2]
    dostime = dt[3] << 11 | dt[4] << 5 | (dt[5] // 2)
    name = info.filename.encode("ascii")
    return _CENTRAL.pack(zipfile.stringCentralDir, info.create_version, info.create_system, info.extract_version,
                         info.reserved, info.flag_bits, info.compress_type, dostime, dosdate, info.CRC,
                         info.compress_size, info.file_size, len(name), 0, 0, 0, info.internal_attr,
                         info.external_attr, info.header_offset) + name


def save_npz_zipfile(f, arrays: dict) -> None:
    """The zipfile module's way to :func:`save_npz`'s bytes (the reference; any member)."""
    with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as z:
        for name, value in arrays.items():
            with z.open(_member_info(name + ".npy"), "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def write_ply(path: str | os.PathLike, points, colors=None, attributes=None, comments=(), overwrite: bool = False) -> None:
    """Write points (N, >=3) as a binary PLY with colours (N, 3) uint8 and per-point attributes
    (see :func:`delis.io.ply.ply_bytes`), atomically."""
    from .ply import ply_bytes

    data = ply_bytes(points, colors, attributes, comments)
    atomic_write(path, lambda f: f.write(data), overwrite)


def write_segments(path: str | os.PathLike, segments, overwrite: bool = False) -> None:
    """Write :class:`~delis.io.segments.Segments` as an npz (uncompressed: it is read back at once;
    reproducible bytes, see :func:`save_npz`)."""
    arrays = segments.to_arrays()
    atomic_write(path, lambda f: save_npz(f, arrays), overwrite)


def write_jsonl(records, stream) -> None:
    """One compact JSON object a line, flushed, so a pipe sees each scan as soon as it is done."""
    for r in records:
        stream.write(json.dumps(r, separators=(",", ":")) + "\n")
    stream.flush()


def write_classified(segments, out_dir: str, overwrite: bool = False, min_score: float = 0.0,
                     misc: bool = True, npz: bool = True, kitti: bool = True) -> list[str]:
    """Write ``<out>/<frame>.npz`` (every cluster) and, with a calib, ``<out>/<frame>.txt``
    (clusters scoring at least ``min_score``; without the Misc ones unless ``misc``), atomically;
    ``npz``/``kitti`` False leave that file out. -> paths."""
    from .kitti import format_label
    from .records import kitti_objects

    paths = []
    if npz:
        paths.append(os.path.join(out_dir, f"{segments.frame}.npz"))
        write_segments(paths[-1], segments, overwrite=overwrite)
    if kitti and segments.calib is not None:
        txt = os.path.join(out_dir, f"{segments.frame}.txt")
        text = format_label(kitti_objects(segments, min_score, misc))
        atomic_write(txt, lambda f: f.write(text), overwrite=overwrite, mode="w")
        paths.append(txt)
    return paths
