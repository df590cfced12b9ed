"""3D boxes in the Velodyne frame: corners, points-in-box and box fitting.

A box is a row ``(x, y, z, l, w, h, yaw)``: ``x, y, z`` is the centre of the box (not its bottom),
``l`` is the extent along the heading, ``w`` across it, ``h`` vertical, and ``yaw`` the heading
about +z measured from +x (counter-clockwise seen from above), in radians. Arrays of boxes are
``(M, 7)`` float64.
"""

from __future__ import annotations

import numpy as np

BOX_FIELDS = ("x", "y", "z", "l", "w", "h", "yaw")


def float32_rows(points: np.ndarray) -> bool:
    """Whether ``points`` are the (N, >=3) float32 C-contiguous rows that the compiled passes over
    a scan take (``point_rows`` in delis/native/glue.c); other points take their numpy paths."""
    return (points.dtype == np.float32 and points.ndim == 2 and points.shape[1] >= 3
            and points.flags.c_contiguous)


def xyz_rows(points: np.ndarray, idx: np.ndarray, dtype) -> np.ndarray:
    """``points[idx, :3]`` as ``dtype`` (N, 3): the same values, by ``np.take`` of whole rows, some
    ten times faster than numpy's fancy indexing with a slice (0.05 against 0.5 ms for 60k rows)."""
    return np.asarray(np.take(points, idx, axis=0)[:, :3], dtype=dtype)


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners of boxes.

    boxes: (M, 7). Returns (M, 8, 3): the four bottom corners counter-clockwise from
    (+l/2, +w/2) seen from above, then the four top corners in the same order.
    """
    boxes = np.atleast_2d(np.asarray(boxes, dtype=np.float64))
    l, w, h = boxes[:, 3:4], boxes[:, 4:5], boxes[:, 5:6]
    sx = np.array([1, -1, -1, 1, 1, -1, -1, 1], dtype=np.float64) / 2
    sy = np.array([1, 1, -1, -1, 1, 1, -1, -1], dtype=np.float64) / 2
    sz = np.array([-1, -1, -1, -1, 1, 1, 1, 1], dtype=np.float64) / 2
    lx, ly, lz = l * sx, w * sy, h * sz  # (M, 8)
    c, s = np.cos(boxes[:, 6:7]), np.sin(boxes[:, 6:7])
    x = boxes[:, 0:1] + c * lx - s * ly
    y = boxes[:, 1:2] + s * lx + c * ly
    z = boxes[:, 2:3] + lz
    return np.stack([x, y, z], axis=-1)


def points_in_boxes(points: np.ndarray, boxes: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points lie inside which boxes.

    points: (N, >=3); boxes: (M, 7); margin: metres added on every side.
    Returns (M, N) bool.
    """
    pts = np.asarray(points)[:, :3].astype(np.float64, copy=False)
    boxes = np.atleast_2d(np.asarray(boxes, dtype=np.float64))
    out = np.zeros((len(boxes), len(pts)), dtype=bool)
    for i, b in enumerate(boxes):
        # cheap axis-aligned prefilter on the bounding circle, then the exact test
        r = 0.5 * np.hypot(b[3], b[4]) + margin
        cand = np.flatnonzero((np.abs(pts[:, 0] - b[0]) <= r) & (np.abs(pts[:, 1] - b[1]) <= r)
                              & (np.abs(pts[:, 2] - b[2]) <= b[5] / 2 + margin))
        if cand.size == 0:
            continue
        d = pts[cand] - b[:3]
        c, s = np.cos(b[6]), np.sin(b[6])
        u = c * d[:, 0] + s * d[:, 1]
        v = -s * d[:, 0] + c * d[:, 1]
        inside = (np.abs(u) <= b[3] / 2 + margin) & (np.abs(v) <= b[4] / 2 + margin)
        out[i, cand[inside]] = True
    return out


def fit_box(points: np.ndarray) -> np.ndarray:
    """Fit an oriented 3D box to one cluster: (N, >=3) -> (7,). See :func:`fit_boxes`."""
    p = np.asarray(points, dtype=np.float64)[:, :3]
    return fit_boxes(p, np.zeros(len(p), dtype=np.int64), 1)[0]


def fit_boxes(points: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """Fit an oriented 3D box to every cluster of a scan at once.

    points: (N, >=3); labels: (N,) cluster id 0..k-1 (others ignored); k: number of clusters.
    The BEV rectangle is the smallest-area one around the cluster's convex hull (exact: one
    side of the minimum rectangle lies on a hull edge); the z extent is the points' min..max.
    Returns (k, 7) ``(x, y, z, l, w, h, yaw)`` with ``l >= w`` and yaw in [-pi/2, pi/2).
    The sort by cluster, x and y, the hull and the calipers run in one compiled pass over all
    clusters (C, ``delis/native/boxes.c``).
    """
    from ._native import fit_boxes as _fit

    out = np.empty((k, 7))
    _fit(np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float64),
         np.ascontiguousarray(labels, dtype=np.int64), int(k), out)
    return out
