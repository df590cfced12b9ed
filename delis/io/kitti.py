"""KITTI object-format files: Velodyne scans, calib and label_2.

This is the only place where the camera frame exists. Label boxes are converted to the
Velodyne frame once, here, with the frame's own calib (see :func:`objects_to_velo_boxes`),
and predicted Velodyne boxes go back to KITTI label lines through :func:`velo_box_to_object`.

KITTI label line (15 fields, plus an optional 16th score)::

    type truncated occluded alpha  x1 y1 x2 y2  h w l  x y z  rotation_y  [score]

``x y z`` is the bottom centre of the box in the rectified camera frame (x right, y down,
z forward), ``rotation_y`` the yaw about the camera's y axis.
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass, replace

import numpy as np

from ..calib import KITTI_IMAGE_SIZE, Calib  # noqa: F401  (re-exported: delis.io.kitti.Calib)
from ..errors import CalibError, InputError, LabelError
from .base import read_text

#: Classes a KITTI label file may hold.
KITTI_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare")


def read_velodyne(path: str | os.PathLike) -> np.ndarray:
    """Read a Velodyne ``.bin`` scan.

    Returns points: (N, 4) float32, x y z reflectance in the Velodyne frame.
    Raises :class:`InputError` for a missing file, a size that is not a multiple of 16 bytes,
    or an empty scan. Non-finite points are *not* handled here; see :func:`drop_non_finite`.
    """
    path = os.fspath(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):   # a named pipe or a device: no size before it is read
            with open(path, "rb") as f:
                return parse_velodyne(f.read(), path)
        check_scan_size(st.st_size, path)
        return np.fromfile(path, dtype=np.float32).reshape(-1, 4)
    except OSError as e:
        raise InputError(f"cannot read scan: {e.strerror or e}", path) from None


def parse_velodyne(data: bytes, path: str = "<stdin>") -> np.ndarray:
    """A Velodyne scan from bytes (e.g. standard input): (N, 4) float32, checked as a file is."""
    check_scan_size(len(data), path)
    return np.frombuffer(data, dtype=np.float32).reshape(-1, 4).copy()


def check_scan_size(size: int, path: str) -> None:
    if size % 16:
        raise InputError(f"size {size} bytes is not a multiple of 16 (4 float32 per point); "
                         "not a KITTI Velodyne scan, or truncated", path)
    if size == 0:
        raise InputError("empty scan (0 points)", path)


def drop_non_finite(points: np.ndarray, path: str | None = None) -> tuple[np.ndarray, int]:
    """Drop points with NaN or inf coordinates. Returns (points, number dropped).

    Raises :class:`InputError` when no finite point is left.
    """
    ok = np.isfinite(points[:, :3]).all(axis=1)
    n_bad = int(len(points) - ok.sum())
    if n_bad == len(points):
        raise InputError("every point has a NaN or inf coordinate", path)
    return (points if n_bad == 0 else points[ok]), n_bad


def read_calib(path: str | os.PathLike) -> Calib:
    """Read a KITTI object calib file (``P2``, ``R0_rect``, ``Tr_velo_to_cam``)."""
    path = os.fspath(path)
    lines = read_text(path, CalibError, "calib").splitlines()
    values: dict[str, np.ndarray] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        if not sep:
            raise CalibError(f"line {n}: expected 'NAME: values', got {line[:40]!r}", path)
        try:
            values[key.strip()] = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:
            raise CalibError(f"line {n}: {key.strip()} holds a value that is not a number", path) from None
    need = {"P2": 12, "R0_rect": 9}
    tr_key = "Tr_velo_to_cam" if "Tr_velo_to_cam" in values else "Tr_velo_cam"
    need[tr_key] = 12
    for k, size in need.items():
        if k not in values:
            raise CalibError(f"no {k} in calib", path)
        if values[k].size != size:
            raise CalibError(f"{k} has {values[k].size} values, expected {size}", path)
    return Calib(values["P2"].reshape(3, 4), values["R0_rect"].reshape(3, 3),
                 values[tr_key].reshape(3, 4), path)


@dataclass(frozen=True)
class KittiObject:
    """One line of a KITTI label file, in its own (camera) frame."""

    type: str
    truncated: float = 0.0
    occluded: int = 0
    alpha: float = -10.0
    bbox: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    dimensions: tuple[float, float, float] = (-1.0, -1.0, -1.0)  # h, w, l
    location: tuple[float, float, float] = (-1000.0, -1000.0, -1000.0)  # bottom centre, camera
    rotation_y: float = -10.0
    score: float | None = None

    def to_line(self) -> str:
        """The object as one KITTI label line (16 fields when it has a score)."""
        f = [self.type, f"{self.truncated:.2f}", f"{int(self.occluded):d}", f"{self.alpha:.2f}",
             *(f"{v:.2f}" for v in self.bbox), *(f"{v:.2f}" for v in self.dimensions),
             *(f"{v:.2f}" for v in self.location), f"{self.rotation_y:.2f}"]
        if self.score is not None:
            f.append(f"{self.score:.4f}")
        return " ".join(f)


def parse_label_line(line: str, path: str | None = None, lineno: int | None = None) -> KittiObject:
    """Parse one KITTI label line. Raises :class:`LabelError` naming the file and line."""
    where = f"line {lineno}: " if lineno is not None else ""
    f = line.split()
    if len(f) not in (15, 16):
        raise LabelError(f"{where}expected 15 or 16 fields, got {len(f)}", path)
    try:
        v = [float(x) for x in f[1:]]
    except ValueError:
        raise LabelError(f"{where}a field after the type is not a number", path) from None
    if not all(math.isfinite(x) for x in v):
        raise LabelError(f"{where}a field is NaN or inf", path)
    return KittiObject(f[0], v[0], int(v[1]), v[2], tuple(v[3:7]), tuple(v[7:10]), tuple(v[10:13]),
                       v[13], v[14] if len(v) == 15 else None)


def read_label(path: str | os.PathLike) -> list[KittiObject]:
    """Read a KITTI label_2 file (ground truth, or results with a 16th score column).

    A type that KITTI does not have (:data:`KITTI_TYPES`, e.g. ``Bicycle``) is kept as written, with
    a :class:`UnknownClassWarning` naming the file and line: no delis class takes it, so it is
    neither an object to find nor a DontCare region.
    """
    path = os.fspath(path)
    text = read_text(path, LabelError, "label")
    objs = []
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip():
            o = parse_label_line(line, path, n)
            if o.type not in KITTI_TYPES:
                import warnings

                warnings.warn(f"{path}: line {n}: unknown class {o.type!r} (KITTI's are "
                              f"{', '.join(KITTI_TYPES)}); no delis class takes it", UnknownClassWarning,
                              stacklevel=2)
            objs.append(o)
    return objs


class UnknownClassWarning(UserWarning):
    """A label line whose type is not one of KITTI's."""


def format_label(objects: list[KittiObject]) -> str:
    return "".join(o.to_line() + "\n" for o in objects)


def gt_from_objects(objects: list[KittiObject], calib: Calib | None, label_path: str):
    """(gt_boxes (M, 7), gt_types) for the non-DontCare objects; needs the calib."""
    real = [o for o in objects if o.type != "DontCare"]
    if calib is None:
        raise CalibError("a calib is needed to bring label boxes into the Velodyne frame, and none was found "
                         "(expected calib/<frame>.txt beside label_2/)", label_path)
    return objects_to_velo_boxes(real, calib), [o.type for o in real]


# --- frame conversion -------------------------------------------------------------------------

def objects_to_velo_boxes(objects: list[KittiObject], calib: Calib) -> np.ndarray:
    """KITTI camera-frame objects -> (M, 7) Velodyne boxes ``x y z l w h yaw`` (centre)."""
    if not objects:
        return np.zeros((0, 7))
    loc = np.array([o.location for o in objects], dtype=np.float64)
    h, w, l = np.array([o.dimensions for o in objects], dtype=np.float64).T
    ry = np.array([o.rotation_y for o in objects], dtype=np.float64)
    # the bottom centre goes across, and the box centre is h/2 above it along Velodyne z
    # (the inverse of velo_box_to_object, exactly)
    centre = calib.cam_to_velo(loc)
    centre[:, 2] += h / 2
    # heading: rotation_y = 0 points along camera +x; map the heading vector itself
    head_cam = np.stack([np.cos(ry), np.zeros_like(ry), -np.sin(ry)], axis=1)
    R = np.linalg.inv(calib.velo_to_rect)[:3, :3]
    head = head_cam @ R.T
    yaw = np.arctan2(head[:, 1], head[:, 0])
    return np.column_stack([centre, l, w, h, yaw])


def velo_box_to_object(box: np.ndarray, calib: Calib, type_: str, score: float | None = None,
                       image_size: tuple[int, int] = KITTI_IMAGE_SIZE) -> KittiObject:
    """A Velodyne box ``(7,)`` -> a KITTI label object in the camera frame.

    See :func:`velo_boxes_to_objects`, which does many at once.
    """
    return velo_boxes_to_objects(np.asarray(box, dtype=np.float64)[None], calib, [type_],
                                 None if score is None else [score], image_size)[0]


def velo_boxes_to_objects(boxes: np.ndarray, calib: Calib, types, scores=None,
                          image_size: tuple[int, int] = KITTI_IMAGE_SIZE, drop_empty: bool = False) -> list[KittiObject]:
    """Velodyne boxes (M, 7) -> M KITTI label objects in the camera frame.

    The 2D box is the projection of each box's 8 corners through P2, clipped to the image
    (width, height). Truncation and occlusion are unknown for a prediction and written as -1.
    Alpha is ``rotation_y - atan2(x, z)`` of the box's bottom centre. A box wholly behind the
    camera gets an empty 2D box (0 0 0 0); callers that write KITTI results should drop those
    (``drop_empty``: not returned, so M or fewer objects).
    """
    from ..geometry import box_corners

    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    if not len(b):
        return []
    T = calib.velo_to_rect
    bottom = calib.velo_to_cam(np.column_stack([b[:, 0], b[:, 1], b[:, 2] - b[:, 5] / 2]))
    head = np.column_stack([np.cos(b[:, 6]), np.sin(b[:, 6]), np.zeros(len(b))]) @ T[:3, :3].T
    ry = np.arctan2(-head[:, 2], head[:, 0])
    alpha = (ry - np.arctan2(bottom[:, 0], bottom[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    corners = calib.velo_to_cam(box_corners(b).reshape(-1, 3)).reshape(-1, 8, 3)
    # boxes wholly in front of the camera project in one go; the others corner by corner
    front = (corners[:, :, 2] > _NEAR).all(1)
    behind = (corners[:, :, 2] <= _NEAR).all(1)
    uv, _ = calib.cam_to_image(corners[front].reshape(-1, 3))
    uv = uv.reshape(-1, 8, 2)
    W, H = image_size
    lo = np.clip(uv.min(1), 0, [W - 1, H - 1])
    hi = np.clip(uv.max(1), 0, [W - 1, H - 1])
    fast = {int(k): j for j, k in enumerate(np.flatnonzero(front))}
    # Python floats once for all boxes (the same values as float() of each element)
    lo_l, hi_l, bottom_l, alpha_l, ry_l, b_l = lo.tolist(), hi.tolist(), bottom.tolist(), alpha.tolist(), ry.tolist(), b.tolist()
    out = []
    for k in range(len(b)):
        j = fast.get(k)
        if j is not None:
            (x1, y1), (x2, y2) = lo_l[j], hi_l[j]
            bbox = (0.0, 0.0, 0.0, 0.0) if x2 <= x1 or y2 <= y1 else (x1, y1, x2, y2)
        elif behind[k]:
            bbox = (0.0, 0.0, 0.0, 0.0)
        else:
            bbox = project_box_2d(corners[k], calib, image_size)
        if drop_empty and not (bbox[2] > bbox[0] and bbox[3] > bbox[1]):
            continue
        bk = b_l[k]
        out.append(KittiObject(str(types[k]), -1.0, -1, alpha_l[k], bbox, (bk[5], bk[4], bk[3]), tuple(bottom_l[k]),
                               ry_l[k], None if scores is None else float(scores[k])))
    return out


_NEAR = 0.1  # metres: corners nearer the camera plane than this are clipped along the box edges


def project_box_2d(corners_cam: np.ndarray, calib: Calib,
                   image_size: tuple[int, int] | None = KITTI_IMAGE_SIZE) -> tuple[float, float, float, float]:
    """2D box (x1, y1, x2, y2) of a 3D box's camera-frame corners (8, 3), clipped to the image.

    Corners behind the image plane are clipped against z = 0.1 m along the box edges first,
    so a box that straddles the camera projects correctly. Returns (0, 0, 0, 0) when nothing
    is in front of the camera or the box falls outside the image. ``image_size=None`` gives the
    unclipped projection (for truncation: the share of it outside the image).
    """
    c = np.asarray(corners_cam, dtype=np.float64)
    near = _NEAR
    front = c[:, 2] > near
    if not front.any():
        return (0.0, 0.0, 0.0, 0.0)
    pts = [c[front]]
    if not front.all():  # add where the 12 edges cross the near plane
        edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
        for a, b in edges:
            if front[a] != front[b]:
                t = (near - c[a, 2]) / (c[b, 2] - c[a, 2])
                pts.append((c[a] + t * (c[b] - c[a]))[None])
    uv, _ = calib.cam_to_image(np.concatenate(pts))
    if image_size is None:
        x1, y1 = uv.min(0)
        x2, y2 = uv.max(0)
        return (float(x1), float(y1), float(x2), float(y2))
    W, H = image_size
    x1, y1 = np.clip(uv.min(0), 0, [W - 1, H - 1])
    x2, y2 = np.clip(uv.max(0), 0, [W - 1, H - 1])
    if x2 <= x1 or y2 <= y1:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(x1), float(y1), float(x2), float(y2))


def with_score(obj: KittiObject, score: float) -> KittiObject:
    return replace(obj, score=score)
