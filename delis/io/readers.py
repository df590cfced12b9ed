"""One interface over every input kind: a list of datasets, each yielding :class:`Scan` lazily.

Like kiss-icp's loaders, a dataset has ``len()``, ``frames`` and ``ds[i] -> Scan``; nothing is
read until a scan is asked for, so a 40,000-scan sequence never sits in memory, and a bad scan
raises its own :class:`~delis.errors.InputError` when it is read, so a batch can go on.

Each input kind is a module of its own that builds on :mod:`delis.io.base`; this module only
tells them apart (it imports the kinds, never the reverse). Input kinds:

- a scan file (KITTI ``.bin``, ``.pcd``, ``.ply``, ``.npy``), several, or a glob; a directory of
  them (:mod:`delis.io.files`);
- a KITTI object root: ``velodyne/`` + ``calib/`` (+ ``label_2/``, + ``labels/*.label`` per-point
  labels as ``delis simulate`` writes them); ``.../object`` with ``training/`` inside works too (:mod:`delis.io.objects`);
- a KITTI raw drive ``YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync`` (pykitti; ``tracklet_labels.xml``
  gives the boxes, see :mod:`delis.io.raw`);
- a KITTI tracking root ``training/`` (``velodyne/SSSS/``, ``label_02/``, ``calib/``), one sequence
  ``training/velodyne/SSSS``, or ``training#SSSS`` (see :mod:`delis.io.tracking`);
- an odometry / SemanticKITTI sequence ``sequences/XX`` (``velodyne/``, optional ``labels/``
  and ``calib.txt``), see :mod:`delis.io.semantic`;
- ``-``: one scan on standard input (frame id ``stdin``, :mod:`delis.io.files`);
- a ROS bag: ``*.bag`` (ROS 1), ``*.mcap``, or a ROS 2 bag folder with ``metadata.yaml``, one
  ``sensor_msgs/PointCloud2`` message a scan (:mod:`delis.io.rosbag`; ``topic`` picks the topic).
"""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Iterator, Sequence

from ..errors import InputError
from .base import Dataset, Scan
from .files import SCAN_READERS, BinFiles, PipeScan, ScanFiles, StdinScan, is_scan_file, read_points, scan_files_in
from .kitti import gt_from_objects
from .objects import KittiObjectRoot, attach_object_gt, is_object_root
from .raw import RawDrive, is_raw_drive
from .rosbag import RosBag, is_rosbag
from .semantic import Sequence as SemanticSequence
from .semantic import is_sequence, read_point_labels

# the names this module held before each input kind had a module of its own
__all__ = ["SCAN_READERS", "ScanFiles", "read_points", "BinFiles", "Dataset", "KittiObjectRoot", "RawDrive", "RosBag", "Scan", "SemanticSequence", "StdinScan", "PipeScan",
           "attach_object_gt", "gt_from_objects", "is_object_root", "iter_scans", "open_input", "open_inputs",
           "read_point_labels"]


def open_input(spec: str, topic: str | None = None) -> Dataset:
    """One input argument -> one dataset. Raises :class:`InputError` when nothing is found, or when
    the input cannot be read (a folder without permission: named, not taken for an output's fault).
    ``topic``: a ROS bag's PointCloud2 topic (other inputs ignore it)."""
    try:
        return _open_input(spec, topic)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", e.filename or spec) from None


def _open_input(spec: str, topic: str | None) -> Dataset:
    if spec == "-":
        return StdinScan()
    if "#" in spec and not os.path.exists(spec):
        from .tracking import open_tracking

        ds = open_tracking(spec)
        if ds is not None:
            return ds
    p = Path(spec)
    if any(ch in spec for ch in "*?[") and not p.exists():
        paths = sorted(glob.glob(spec))
        if not paths:
            raise InputError("glob matches no file", spec)
        return _raw_drive_scans(paths) or ScanFiles(paths, root=spec)
    if not p.exists():
        raise InputError("no such file or directory", spec)
    if not p.is_file() and not p.is_dir():   # a named pipe or a device, <(zcat x.bin.gz): one scan
        return PipeScan(spec)
    if is_rosbag(p):
        return RosBag(spec, topic)
    if p.is_file():
        if not is_scan_file(p):
            raise InputError(f"not a scan file (expected {', '.join(SCAN_READERS)}, a directory of them, a KITTI "
                             "object root, a raw drive, a sequence or a ROS bag: .bag, .mcap)", spec)
        return _raw_drive_scans([spec]) or ScanFiles([spec])
    # directories, most specific layout first
    from .tracking import is_tracking_root, is_tracking_sequence_dir, open_tracking

    if is_tracking_root(p) or is_tracking_root(p / "training") or is_tracking_sequence_dir(p):
        return open_tracking(spec)
    if is_object_root(p):
        return KittiObjectRoot(spec)
    if is_object_root(p / "training"):
        return KittiObjectRoot(str(p / "training"))
    if is_raw_drive(p):
        return RawDrive(spec)
    if is_sequence(p):
        return SemanticSequence(spec)
    files = scan_files_in(spec)
    if files:
        return ScanFiles(files, root=spec)
    if (p / "velodyne").is_dir():
        files = scan_files_in(os.path.join(spec, "velodyne"))
        if files:
            return ScanFiles(files, root=spec)
    inside = sorted(c.name for c in p.iterdir() if c.is_dir() and (is_raw_drive(c) or is_sequence(c)
                                                                     or is_object_root(c)))
    if inside:   # a date folder of raw drives, sequences/, ...: say what is there
        shown = ", ".join(inside[:8]) + (f" and {len(inside) - 8} more" if len(inside) > 8 else "")
        raise InputError(f"holds no scans itself, but {len(inside)} drive, sequence or object folder"
                         f"{'s' if len(inside) > 1 else ''} that do: {shown}; give "
                         f"{'one or more of them' if len(inside) > 1 else 'it'}, e.g. {os.path.join(spec, inside[0])}",
                         spec)
    raise InputError(f"directory holds no scans (no {'/'.join('*' + s for s in SCAN_READERS)}, velodyne/, raw drive "
                     "or sequence layout)", spec)


def _raw_drive_scans(paths: list[str]) -> Dataset | None:
    """Scans of one raw drive given as files (a glob of ``DRIVE/velodyne_points/data/*.bin``): the
    drive, limited to them, so that they get the frame ids, calib and tracklets they get when the
    drive folder is given. None when they are not all scans of one raw drive."""
    parts = [Path(os.path.abspath(p)) for p in paths]
    if not all(q.suffix == ".bin" and q.parent.name == "data" and q.parent.parent.name == "velodyne_points"
               for q in parts):
        return None
    drives = {q.parent.parent.parent for q in parts}
    if len(drives) != 1 or not is_raw_drive(next(iter(drives))):
        return None
    ds = RawDrive(str(next(iter(drives))))
    wanted = {os.path.realpath(q) for q in parts}
    keep = [i for i, f in enumerate(ds.paths) if os.path.realpath(f) in wanted]
    if len(keep) != len(wanted):
        return None
    ds.paths = [ds.paths[i] for i in keep]
    ds.frames = [ds.frames[i] for i in keep]
    return ds


def open_inputs(inputs: Sequence[str], topic: str | None = None) -> list[Dataset]:
    """Every input argument opened; raises on the first that holds no scans."""
    if not inputs:
        raise InputError("no input given")
    return [open_input(s, topic) for s in inputs]


def iter_scans(inputs: Sequence[str], topic: str | None = None) -> Iterator[Scan]:
    """All scans of all inputs, in order, read lazily."""
    for ds in open_inputs(inputs, topic):
        yield from ds
