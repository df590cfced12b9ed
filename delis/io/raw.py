"""KITTI raw drives (``YYYY_MM_DD/YYYY_MM_DD_drive_NNNN_sync``), read with pykitti.

pykitti reads the scans and the calib; it has no parser for ``tracklet_labels.xml``, so
:func:`read_tracklets` is ours. Tracklet poses are already in the Velodyne frame: ``tx ty tz``
is the bottom centre of the box, ``rz`` the yaw; ``h w l`` are per tracklet. The scans' times
(``stamps_ns``, for the detections MCAP) are read from ``velodyne_points/timestamps.txt`` to the
nanosecond, as UTC, as kitti2mcap reads them (pykitti keeps microseconds, and only the oxts').
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .base import Calib, Dataset, Scan
from .kitti import read_velodyne

_DRIVE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_(sync|extract)$")


def read_velo_stamps(path: str | os.PathLike, stems: list[str]) -> list[int] | None:
    """ns since the epoch of each scan (named by its file's number ``stems``) from the lines of a
    drive's ``velodyne_points/timestamps.txt`` (``2011-09-26 13:02:25.951199337``, read as UTC, as
    kitti2mcap does); None when the file is missing, or lacks or garbles a line a scan needs."""
    from datetime import datetime, timezone

    try:
        with open(path) as f:
            lines = f.read().splitlines()
        out = []
        for stem in stems:
            day, _, frac = lines[int(stem)].strip().partition(".")
            sec = int(datetime.strptime(day, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc).timestamp())
            if not frac.isdigit():
                return None
            out.append(sec * 1_000_000_000 + int(frac.ljust(9, "0")[:9]))
    except (OSError, IndexError, ValueError):
        return None
    return out


def is_raw_drive(p: Path) -> bool:
    return bool(_DRIVE.match(p.name)) and (p / "velodyne_points").is_dir()


@dataclass(frozen=True)
class TrackletPose:
    """One tracklet box in one frame: ``type``, ``box`` (7,) ``x y z l w h yaw`` (centre, Velodyne
    frame), the pose's ``occlusion`` and ``truncation`` states as the XML holds them
    (occlusion -1 unset, 0 visible, 1 partly, 2 fully; truncation -1 unset, 0 in the image,
    1 truncated, 2 out of the image, 99 behind the image), and ``track``, the index of its
    tracklet in the file (the same object in every frame)."""

    type: str
    box: np.ndarray
    occlusion: int = -1
    truncation: int = -1
    track: int = -1


def read_tracklet_poses(path: str) -> dict[int, list[TrackletPose]]:
    """Parse ``tracklet_labels.xml`` -> {frame index: [TrackletPose, ...]}.

    Boxes have z at the box centre. Poses whose truncation state is 99 (behind the image, the
    devkit's "ignore") are skipped.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError, LookupError, ValueError) as e:  # LookupError: an unknown encoding="..."
        raise InputError(f"cannot parse tracklets: {e}", path) from None
    tracklets = root.find("tracklets")
    if tracklets is None:
        raise InputError("no <tracklets> element", path)
    out: dict[int, list[TrackletPose]] = defaultdict(list)
    for track, item in enumerate(tracklets.findall("item")):
        try:
            typ = item.findtext("objectType")
            h, w, l = (float(item.findtext(k)) for k in ("h", "w", "l"))
            first = int(item.findtext("first_frame"))
            poses = item.find("poses")
            for j, pose in enumerate(poses.findall("item") if poses is not None else []):
                trunc = int(pose.findtext("truncation", "-1"))
                if trunc == 99:
                    continue
                occ = int(pose.findtext("occlusion", "-1"))
                tx, ty, tz, rz = (float(pose.findtext(k)) for k in ("tx", "ty", "tz", "rz"))
                out[first + j].append(TrackletPose(typ, np.array([tx, ty, tz + h / 2, l, w, h, rz]), occ, trunc,
                                                    track))
        except (TypeError, ValueError):
            raise InputError("a tracklet has a missing or non-numeric field", path) from None
    return dict(out)


def read_tracklets(path: str) -> dict[int, list[tuple[str, np.ndarray]]]:
    """Parse ``tracklet_labels.xml`` -> {frame index: [(type, box (7,)), ...]} (see
    :func:`read_tracklet_poses`, which keeps the occlusion and truncation states too)."""
    return {k: [(p.type, p.box) for p in v] for k, v in read_tracklet_poses(path).items()}


#: Tracklet object types that KITTI object labels spell otherwise.
TRACKLET_TO_KITTI_TYPE = {"Person (sitting)": "Person_sitting"}


def tracklets_to_objects(poses: list[TrackletPose], calib: Calib, image_size=None) -> list:
    """One frame's tracklet poses -> KITTI label objects (camera frame), as label_2 would hold them.

    The box, location, rotation_y, alpha and the 2D box (the 3D box's corners projected with P2
    and clipped to the image) come from :func:`delis.io.kitti.velo_boxes_to_objects`. The two
    fields the devkit's difficulty needs besides the 2D height come from the pose's own states,
    not invented:

    * ``occluded`` = the pose's occlusion state, which uses KITTI's scale (0 fully visible,
      1 partly occluded, 2 largely occluded); unset (-1) becomes 3, KITTI's "unknown";
    * ``truncated``: state 0 (in the image) -> 0.0; state 1 (truncated) -> the share of the
      unclipped 2D box (the projected corners) that lies outside the image, as KITTI defines
      truncation; state 2 (out of the image) -> 1.0 (its 2D box is empty or a sliver, so the devkit
      ignores it); unset (-1) -> that same measured share. Poses behind the image (99) were
      dropped by :func:`read_tracklet_poses`.

    ``Person (sitting)`` becomes ``Person_sitting``.
    """
    from dataclasses import replace

    from ..geometry import box_corners
    from .kitti import KITTI_IMAGE_SIZE, project_box_2d, velo_boxes_to_objects

    if not poses:
        return []
    size = image_size or KITTI_IMAGE_SIZE
    boxes = np.array([p.box for p in poses], dtype=np.float64).reshape(-1, 7)
    types = [TRACKLET_TO_KITTI_TYPE.get(p.type, p.type) for p in poses]
    objs = velo_boxes_to_objects(boxes, calib, types, image_size=size)
    out = []
    for p, o, b in zip(poses, objs, boxes):
        occ = p.occlusion if p.occlusion in (0, 1, 2) else 3
        if p.truncation == 0:
            trunc = 0.0
        elif p.truncation == 2:
            trunc = 1.0
        else:
            corners = calib.velo_to_cam(box_corners(b[None]).reshape(-1, 3))
            x1, y1, x2, y2 = project_box_2d(corners, calib, None)
            area = max(x2 - x1, 0.0) * max(y2 - y1, 0.0)
            W, H = size
            inside = max(min(x2, W - 1) - max(x1, 0.0), 0.0) * max(min(y2, H - 1) - max(y1, 0.0), 0.0)
            trunc = float(np.clip(1.0 - inside / area, 0.0, 1.0)) if area > 0 else 1.0
        out.append(replace(o, truncated=round(trunc, 2), occluded=occ))
    return out


class RawDrive(Dataset):
    kind = "raw drive"

    def __init__(self, root: str):
        import pykitti

        p = Path(root).resolve()
        m = _DRIVE.match(p.name)
        if not m:
            raise InputError("not a raw drive folder (YYYY_MM_DD_drive_NNNN_sync)", root)
        date, drive, kind = m.groups()
        self.root = os.fspath(root)
        try:
            self.data = pykitti.raw(str(p.parent.parent), date, drive, dataset=kind)
        except (OSError, KeyError, ValueError) as e:
            raise InputError(f"pykitti cannot read the drive (calib_*.txt beside it and oxts/ inside it are "
                             f"needed): {e}", root) from None
        self.paths = list(self.data.velo_files)
        if not self.paths:
            raise InputError("raw drive has no velodyne_points/data/*.bin scans", root)
        self.frames = [f"{p.name}_{Path(f).stem}" for f in self.paths]
        self.stamps_ns = read_velo_stamps(p / "velodyne_points" / "timestamps.txt",
                                          [Path(f).stem for f in self.paths])
        c = self.data.calib
        self.calib = Calib(np.asarray(c.P_rect_20), np.asarray(c.R_rect_00)[:3, :3],
                           np.asarray(c.T_cam0_velo_unrect)[:3, :4], str(p.parent / "calib_velo_to_cam.txt"))
        tpath = p / "tracklet_labels.xml"
        self.tracklet_path = str(tpath)
        self.poses = read_tracklet_poses(str(tpath)) if tpath.exists() else None
        self.tracklets = (None if self.poses is None else
                          {k: [(q.type, q.box) for q in v] for k, v in self.poses.items()})

    def path_of(self, i: int) -> str:
        return self.paths[i]

    def label_objects(self, i: int) -> list | None:
        """Scan ``i``'s tracklets as KITTI label objects in the camera frame (see
        :func:`tracklets_to_objects`); None when the drive has no ``tracklet_labels.xml``."""
        if self.poses is None:
            return None
        return tracklets_to_objects(self.poses.get(int(Path(self.paths[i]).stem), []), self.calib)

    def __getitem__(self, i: int) -> Scan:
        scan = Scan(self.frames[i], self.paths[i], read_velodyne(self.paths[i]), calib=self.calib)
        if self.tracklets is not None and self.read_labels:
            idx = int(Path(self.paths[i]).stem)
            objs = self.tracklets.get(idx, [])
            scan.gt_types = [t for t, _ in objs]
            scan.gt_boxes = np.array([b for _, b in objs]).reshape(-1, 7)
        return scan
