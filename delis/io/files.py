"""Loose scan files as an input kind: one or more files, a glob, a directory; and standard input.

A scan file is any of :data:`SCAN_READERS`: a KITTI Velodyne ``.bin``, a ``.pcd``, a ``.ply`` or
a ``.npy``, told apart by the suffix (standard input by its first bytes). Adding a format is a
module with a ``read_x(path) -> (N, 4) float32`` and one line here.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import InputError
from .base import Dataset, Scan
from .kitti import parse_velodyne, read_velodyne
from .npy import looks_like_npy, parse_npy, read_npy
from .objects import attach_object_gt
from .pcd import looks_like_pcd, parse_pcd, read_pcd
from .ply import looks_like_ply, parse_ply, read_ply

#: suffix (lower case) -> reader: path -> points (N, 4) float32 ``x y z intensity``.
SCAN_READERS: dict[str, Callable[[str], np.ndarray]] = {
    ".bin": read_velodyne, ".pcd": read_pcd, ".ply": read_ply, ".npy": read_npy}


def is_scan_file(path: str | os.PathLike) -> bool:
    return Path(path).suffix.lower() in SCAN_READERS


def read_points(path: str | os.PathLike) -> np.ndarray:
    """Any scan file -> points (N, 4) float32. A suffix delis does not know is read as a ``.bin``."""
    path = os.fspath(path)
    return SCAN_READERS.get(Path(path).suffix.lower(), read_velodyne)(path)


def parse_points(data: bytes, path: str = "<stdin>") -> np.ndarray:
    """A scan from bytes, its format told by its first bytes (PLY, NPY, PCD), else a ``.bin``."""
    if looks_like_ply(data):
        return parse_ply(data, path)
    if looks_like_npy(data):
        return parse_npy(data, path)
    if looks_like_pcd(data):
        return parse_pcd(data, path)
    return parse_velodyne(data, path)


def scan_files_in(directory: str) -> list[str]:
    """The scan files directly in ``directory``, sorted (hidden files left out, as a glob does; a
    named pipe counts, and is read as it comes)."""
    return sorted(os.path.join(directory, f) for f in os.listdir(directory)
                  if is_scan_file(f) and not f.startswith(".") and _file_or_pipe(os.path.join(directory, f)))


def _file_or_pipe(path: str) -> bool:
    try:
        mode = os.stat(path).st_mode
    except OSError:   # a broken link: not a scan here, as before
        return False
    return stat.S_ISREG(mode) or stat.S_ISFIFO(mode)


class ScanFiles(Dataset):
    """Loose scan files (``.bin``, ``.pcd``, ``.ply``, ``.npy``); the frame id is the file's stem.

    A file inside an object root's ``velodyne/`` picks up its calib and label. Two files with
    the same stem (``000001.bin`` and ``000001.pcd``) are refused: their outputs would collide.
    """

    kind = "scans"

    def __init__(self, paths: Sequence[str], root: str = ""):
        self.paths = [os.fspath(p) for p in paths]
        self.frames = [Path(p).stem for p in self.paths]
        self.root = root or (os.path.dirname(self.paths[0]) if self.paths else "")
        seen: dict[str, str] = {}
        for p, f in zip(self.paths, self.frames):
            if f in seen and os.path.dirname(seen[f]) == os.path.dirname(p):
                raise InputError(f"two scans are named {f} ({os.path.basename(seen[f])} and {os.path.basename(p)}); "
                                 "their outputs would overwrite each other", os.path.dirname(p) or ".")
            seen[f] = p

    def path_of(self, i: int) -> str:
        return self.paths[i]

    def __getitem__(self, i: int) -> Scan:
        path = self.paths[i]
        if Path(path).suffix.lower() == ".pcd":   # a PCD may give each point's ring (scan.extra["ring"])
            from .pcd import read_pcd_rings

            pts, ring = read_pcd_rings(path)
            scan = Scan(self.frames[i], path, pts)
            if ring is not None:
                scan.extra["ring"] = ring
        else:
            scan = Scan(self.frames[i], path, read_points(path))
        parent = Path(path).parent
        if parent.name == "velodyne":
            attach_object_gt(scan, parent.parent, self.frames[i], self.read_labels)
        return scan


#: the name this class had when it read ``.bin`` only
BinFiles = ScanFiles


class StdinScan(Dataset):
    """One scan read from standard input (``-``), frame id ``stdin``: ``cat x.bin | delis segment -``.

    PLY, NPY and PCD are told by their first bytes; anything else is read as a ``.bin``."""

    kind = "standard input"

    def __init__(self, stream=None):
        import sys

        self.root = "-"
        self.frames = ["stdin"]
        self._stream = stream if stream is not None else sys.stdin.buffer

    def path_of(self, i: int) -> str:
        return "<stdin>"

    def __getitem__(self, i: int) -> Scan:
        return Scan("stdin", "<stdin>", parse_points(self._stream.read()))


class PipeScan(Dataset):
    """One scan read from a named pipe or a device given by its path: ``delis run <(zcat x.bin.gz)``,
    a FIFO, ``/dev/stdin``. It is read once, as it comes, and its format told by its first bytes as
    standard input's is; the frame id is the name's stem (``--frame`` renames it)."""

    kind = "pipe"

    def __init__(self, path: str):
        self.root = path
        self.frames = [Path(path).stem or "stdin"]

    def path_of(self, i: int) -> str:
        return self.root

    def __getitem__(self, i: int) -> Scan:
        try:
            with open(self.root, "rb") as f:
                data = f.read()
        except OSError as e:
            raise InputError(f"cannot read scan: {e.strerror or e}", self.root) from None
        return Scan(self.frames[0], self.root, parse_points(data, self.root))
