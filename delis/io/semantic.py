"""KITTI odometry / SemanticKITTI sequences: ``sequences/XX/{velodyne,labels}/NNNNNN.*``.

``labels/NNNNNN.label`` holds one uint32 per point, ``semantic | instance << 16``. Objects of the
classes delis names (cars, other vehicles, people, cyclists) become ground-truth boxes fitted to
their instance's points, so every evaluation that works on KITTI boxes works here too; the
per-point instance labels are kept for point-IoU matching.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path

import numpy as np

from ..errors import CalibError, InputError
from .base import Calib, Dataset, Scan, read_text
from .kitti import read_velodyne

#: SemanticKITTI classes that count as ground (road, parking, sidewalk, other-ground, terrain,
#: and lane-marking, which is painted road).
GROUND_CLASSES = (40, 44, 48, 49, 60, 72)

#: SemanticKITTI semantic id -> KITTI type, for the object classes (moving variants included).
SEMANTIC_TO_KITTI = {
    10: "Car", 252: "Car",
    13: "Truck", 16: "Tram", 18: "Truck", 20: "Van", 256: "Tram", 257: "Truck", 258: "Truck", 259: "Van",
    30: "Pedestrian", 254: "Pedestrian",
    31: "Cyclist", 32: "Cyclist", 253: "Cyclist", 255: "Cyclist",
}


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


def is_sequence(p: Path) -> bool:
    return (p / "velodyne").is_dir() and ((p / "labels").is_dir() or (p / "calib.txt").exists()
                                          or (p / "times.txt").exists() or p.parent.name == "sequences")


def read_sequence_calib(path: str) -> Calib:
    """Odometry ``calib.txt``: P0..P3 and ``Tr`` (Velodyne -> cam0); the cameras are rectified (R0 = I)."""
    vals = {}
    lines = read_text(path, CalibError, "calib").splitlines()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        key, _, rest = line.partition(":")
        try:
            vals[key.strip()] = np.array([float(v) for v in rest.split()])
        except ValueError:
            raise CalibError(f"line {n}: {key.strip()} holds a value that is not a number", path) from None
    for k in ("P2", "Tr"):
        if k not in vals or vals[k].size != 12:
            raise CalibError(f"no 12-value {k} in sequence calib", path)
    return Calib(vals["P2"].reshape(3, 4), np.eye(3), vals["Tr"].reshape(3, 4), path)


def instance_boxes(points: np.ndarray, semantic: np.ndarray, instance: np.ndarray):
    """Boxes of the object instances: ((M, 7), types, instance keys (M,) = semantic << 16 | instance)."""
    from ..geometry import fit_box

    key = (semantic.astype(np.int64) << 16) | instance.astype(np.int64)
    boxes, types, keys = [], [], []
    for k in np.unique(key[instance > 0]):
        sem = int(k >> 16)
        if sem not in SEMANTIC_TO_KITTI:
            continue
        m = key == k
        if m.sum() < 3:
            continue
        boxes.append(fit_box(points[m, :3]))
        types.append(SEMANTIC_TO_KITTI[sem])
        keys.append(int(k))
    return (np.array(boxes).reshape(-1, 7), types, np.array(keys, dtype=np.int64))


class Sequence(Dataset):
    kind = "sequence"

    def __init__(self, root: str):
        self.root = os.fspath(root)
        self.paths = sorted(glob.glob(os.path.join(self.root, "velodyne", "*.bin")))
        if not self.paths:
            raise InputError("sequence has no velodyne/*.bin scans", self.root)
        self.frames = [Path(p).stem for p in self.paths]
        calib_path = os.path.join(self.root, "calib.txt")
        self.calib = read_sequence_calib(calib_path) if os.path.exists(calib_path) else None

    def path_of(self, i: int) -> str:
        return self.paths[i]

    def __getitem__(self, i: int) -> Scan:
        path = self.paths[i]
        scan = Scan(self.frames[i], path, read_velodyne(path), calib=self.calib)
        label_path = os.path.join(self.root, "labels", f"{self.frames[i]}.label")
        if self.read_labels and os.path.exists(label_path):
            scan.semantic, scan.instance = read_point_labels(label_path, len(scan.points))
            scan.gt_boxes, scan.gt_types, keys = instance_boxes(scan.points, scan.semantic, scan.instance)
            scan.extra["gt_instance_keys"] = keys
        return scan
