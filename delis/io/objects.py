"""The KITTI object layout as an input kind: ``velodyne/NNNNNN.bin``, ``calib/``, ``label_2/``.

The file formats themselves (scan, calib, label lines) are read by :mod:`delis.io.kitti`; the
per-point ``labels/NNNNNN.label`` that ``delis simulate`` writes by :mod:`delis.io.semantic`.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from .base import Dataset, Scan
from .kitti import gt_from_objects, read_calib, read_label, read_velodyne
from .semantic import read_point_labels


def is_object_root(p: Path) -> bool:
    return (p / "velodyne").is_dir() and ((p / "calib").is_dir() or (p / "label_2").is_dir())


def attach_object_gt(scan: Scan, root: Path, frame: str, labels: bool = True) -> None:
    """Fill ``scan``'s calib, label objects, boxes and per-point labels from an object root
    (with ``labels`` False the calib only)."""
    calib_path = root / "calib" / f"{frame}.txt"
    label_path = root / "label_2" / f"{frame}.txt"
    pl_path = root / "labels" / f"{frame}.label"
    if calib_path.exists():
        scan.calib = read_calib(calib_path)
    if not labels:
        return
    if label_path.exists():
        scan.objects = read_label(label_path)
        scan.gt_boxes, scan.gt_types = gt_from_objects(scan.objects, scan.calib, str(label_path))
    if pl_path.exists():
        scan.semantic, scan.instance = read_point_labels(str(pl_path), len(scan.points))
        ids = label_instances(scan)
        if ids is not None:
            scan.extra["gt_instance_ids"] = ids


def label_instances(scan: Scan):
    """(M,) the per-point instance of each labelled object, where the per-point labels follow
    ``delis simulate``'s rule (the instance is the object's 1-based line in label_2, DontCare
    lines last): then an object's points are the points its rays hit, range noise and all, not
    the points inside its box. Simulated boxes are the shapes' own, so the noise puts a median
    18% of a car's points just outside its box, where a KITTI annotator's box would hold them.
    None where the labels do not follow the rule (checked: each line's instance must hold most
    of the labelled points inside its box) or there are no objects."""
    if scan.objects is None or scan.gt_boxes is None or scan.instance is None or not len(scan.gt_boxes):
        return None
    from ..geometry import points_in_boxes

    lines = np.array([i + 1 for i, o in enumerate(scan.objects) if o.type != "DontCare"], dtype=np.int64)
    if len(lines) != len(scan.gt_boxes):
        return None
    inside = points_in_boxes(scan.points, scan.gt_boxes, 0.0)
    for line, m in zip(lines, inside):
        held = scan.instance[m]
        held = held[held > 0]
        if len(held) and np.count_nonzero(held == line) * 2 <= len(held):
            return None
    return lines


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
        attach_object_gt(scan, Path(self.root), self.frames[i], self.read_labels)
        return scan
