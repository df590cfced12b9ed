"""One interface over every input kind: a list of datasets, each yielding :class:`Scan` lazily.

Like kiss-icp's loaders, a dataset has ``len()``, ``frames`` and ``ds[i] -> Scan``; nothing is
read until a scan is asked for, so a 40,000-scan sequence never sits in memory, and a bad scan
raises its own :class:`~delis.errors.InputError` when it is read, so a batch can go on.

Input kinds (:func:`open_inputs` tells them apart):

- a ``.bin`` file, several, or a glob; a directory of ``.bin``;
- a KITTI object root: ``velodyne/`` + ``calib/`` (+ ``label_2/``, + ``labels/*.label`` per-point
  labels as ``delis simulate`` writes them); ``.../object`` with ``training/`` inside works too;
- a KITTI raw drive ``YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync`` (pykitti; ``tracklet_labels.xml``
  gives the boxes, see :mod:`delis.io.raw`);
- an odometry / SemanticKITTI sequence ``sequences/XX`` (``velodyne/``, optional ``labels/``
  and ``calib.txt``), see :mod:`delis.io.semantic`;
- ``-``: one scan on standard input (frame id ``stdin``).
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from ..errors import InputError
from .kitti import Calib, KittiObject, objects_to_velo_boxes, read_calib, read_label, read_velodyne


@dataclass
class Scan:
    """One scan and whatever ground truth travels with it.

    points: (N, 4) float32 x y z reflectance, Velodyne frame, exactly as read (non-finite
        points are dropped by the pipeline, not here, so per-point outputs line up with the file).
    calib: the frame's calib, or None.
    objects: KITTI label objects (camera frame) as read, or None when there is no label file.
    gt_boxes: (M, 7) Velodyne boxes of the labelled objects (DontCare excluded), or None.
    gt_types: M type names, parallel to gt_boxes.
    semantic, instance: (N,) uint16 per-point SemanticKITTI labels, or None.
    """

    frame: str
    path: str
    points: np.ndarray
    calib: Calib | None = None
    objects: list[KittiObject] | None = None
    gt_boxes: np.ndarray | None = None
    gt_types: list[str] | None = None
    semantic: np.ndarray | None = None
    instance: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def read_point_labels(path: str, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Read a SemanticKITTI ``.label`` file: uint32 per point, semantic | instance << 16.

    Returns (semantic (N,) uint16, instance (N,) uint16). The count must match the scan.
    """
    try:
        size = os.path.getsize(path)
    except OSError as e:
        raise InputError(f"cannot read point labels: {e.strerror}", path) from None
    if size % 4:
        raise InputError(f"size {size} bytes is not a multiple of 4 (uint32 per point)", path)
    if size // 4 != n_points:
        raise InputError(f"{size // 4} labels for a scan of {n_points} points", path)
    raw = np.fromfile(path, dtype=np.uint32)
    return (raw & 0xFFFF).astype(np.uint16), (raw >> 16).astype(np.uint16)


def gt_from_objects(objects: list[KittiObject], calib: Calib | None, label_path: str):
    """(gt_boxes (M, 7), gt_types) for the non-DontCare objects; needs the calib."""
    real = [o for o in objects if o.type != "DontCare"]
    if calib is None:
        from ..errors import CalibError

        raise CalibError("a calib is needed to bring label boxes into the Velodyne frame, and none was found "
                         "(expected calib/<frame>.txt beside label_2/)", label_path)
    return objects_to_velo_boxes(real, calib), [o.type for o in real]


class Dataset:
    """Base: subclasses fill ``frames`` and implement ``__getitem__``."""

    kind = "scans"
    frames: list[str]
    root: str

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> Scan:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self) -> Iterator[Scan]:
        for i in range(len(self)):
            yield self[i]

    def describe(self) -> str:
        return f"{self.kind} {self.root} ({len(self)} scans)"


class BinFiles(Dataset):
    """Loose ``.bin`` files. A file inside an object root's ``velodyne/`` picks up its calib and label."""

    kind = "scans"

    def __init__(self, paths: Sequence[str], root: str = ""):
        self.paths = [os.fspath(p) for p in paths]
        self.frames = [Path(p).stem for p in self.paths]
        self.root = root or (os.path.dirname(self.paths[0]) if self.paths else "")

    def path_of(self, i: int) -> str:
        return self.paths[i]

    def __getitem__(self, i: int) -> Scan:
        path = self.paths[i]
        scan = Scan(self.frames[i], path, read_velodyne(path))
        parent = Path(path).parent
        if parent.name == "velodyne":
            _attach_object_gt(scan, parent.parent, self.frames[i])
        return scan


def _attach_object_gt(scan: Scan, root: Path, frame: str) -> None:
    calib_path = root / "calib" / f"{frame}.txt"
    label_path = root / "label_2" / f"{frame}.txt"
    pl_path = root / "labels" / f"{frame}.label"
    if calib_path.exists():
        scan.calib = read_calib(calib_path)
    if label_path.exists():
        scan.objects = read_label(label_path)
        scan.gt_boxes, scan.gt_types = gt_from_objects(scan.objects, scan.calib, str(label_path))
    if pl_path.exists():
        scan.semantic, scan.instance = read_point_labels(str(pl_path), len(scan.points))


class StdinScan(Dataset):
    """One scan read from standard input (``-``), frame id ``stdin``: ``cat x.bin | delis segment -``."""

    kind = "standard input"

    def __init__(self, stream=None):
        import sys

        self.root = "-"
        self.frames = ["stdin"]
        self._stream = stream if stream is not None else sys.stdin.buffer

    def path_of(self, i: int) -> str:
        return "<stdin>"

    def __getitem__(self, i: int) -> Scan:
        from .kitti import parse_velodyne

        return Scan("stdin", "<stdin>", parse_velodyne(self._stream.read()))


class KittiObjectRoot(Dataset):
    """A KITTI object folder: ``velodyne/NNNNNN.bin``, ``calib/``, optional ``label_2/`` and ``labels/``."""

    kind = "KITTI object root"

    def __init__(self, root: str):
        self.root = os.fspath(root)
        self.paths = sorted(glob.glob(os.path.join(self.root, "velodyne", "*.bin")))
        if not self.paths:
            raise InputError("KITTI object root has no velodyne/*.bin scans", self.root)
        self.frames = [Path(p).stem for p in self.paths]

    def path_of(self, i: int) -> str:
        return self.paths[i]

    def __getitem__(self, i: int) -> Scan:
        scan = Scan(self.frames[i], self.paths[i], read_velodyne(self.paths[i]))
        _attach_object_gt(scan, Path(self.root), self.frames[i])
        return scan


def is_object_root(p: Path) -> bool:
    return (p / "velodyne").is_dir() and ((p / "calib").is_dir() or (p / "label_2").is_dir())


def open_input(spec: str) -> Dataset:
    """One input argument -> one dataset. Raises :class:`InputError` when nothing is found."""
    if spec == "-":
        return StdinScan()
    p = Path(spec)
    if any(ch in spec for ch in "*?[") and not p.exists():
        paths = sorted(glob.glob(spec))
        if not paths:
            raise InputError("glob matches no file", spec)
        return BinFiles(paths, root=spec)
    if not p.exists():
        raise InputError("no such file or directory", spec)
    if p.is_file():
        if p.suffix != ".bin":
            raise InputError("not a Velodyne scan (expected a .bin file, a directory of them, a KITTI object "
                             "root, a raw drive or a sequence)", spec)
        return BinFiles([spec])
    # directories, most specific layout first
    from .raw import is_raw_drive
    from .semantic import is_sequence

    if is_object_root(p):
        return KittiObjectRoot(spec)
    if is_object_root(p / "training"):
        return KittiObjectRoot(str(p / "training"))
    if is_raw_drive(p):
        from .raw import RawDrive

        return RawDrive(spec)
    if is_sequence(p):
        from .semantic import Sequence as Seq

        return Seq(spec)
    bins = sorted(glob.glob(os.path.join(spec, "*.bin")))
    if bins:
        return BinFiles(bins, root=spec)
    if (p / "velodyne").is_dir():
        bins = sorted(glob.glob(os.path.join(spec, "velodyne", "*.bin")))
        if bins:
            return BinFiles(bins, root=spec)
    raise InputError("directory holds no scans (no *.bin, velodyne/, raw drive or sequence layout)", spec)


def open_inputs(inputs: Sequence[str]) -> list[Dataset]:
    """Every input argument opened; raises on the first that holds no scans."""
    if not inputs:
        raise InputError("no input given")
    return [open_input(s) for s in inputs]


def iter_scans(inputs: Sequence[str]) -> Iterator[Scan]:
    """All scans of all inputs, in order, read lazily."""
    for ds in open_inputs(inputs):
        yield from ds
