"""3D boxes in the Velodyne frame: corners, points-in-box and box fitting.

A box is a row ``(x, y, z, l, w, h, yaw)``: ``x, y, z`` is the centre of the box (not its bottom),
``l`` is the extent along the heading, ``w`` across it, ``h`` vertical, and ``yaw`` the heading
about +z measured from +x (counter-clockwise seen from above), in radians. Arrays of boxes are
``(M, 7)`` float64.
"""

from __future__ import annotations

import numpy as np

BOX_FIELDS = ("x", "y", "z", "l", "w", "h", "yaw")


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


def _hull_2d(xy: np.ndarray) -> np.ndarray:
    """Vertices of the convex hull of 2D points (qhull), or the unique points when degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) < 3:
        return np.unique(xy, axis=0)
    try:
        return xy[ConvexHull(xy).vertices]
    except QhullError:  # collinear or coincident points
        return np.unique(xy, axis=0)


def fit_box(points: np.ndarray, method: str = "min_area") -> np.ndarray:
    """Fit an oriented 3D box to one cluster.

    points: (N, >=3) in the Velodyne frame. method: ``"min_area"`` (the smallest-area BEV
    rectangle, exact, found on the edges of the convex hull) or ``"pca"`` (BEV rectangle
    aligned with the principal axis). The z extent is the points' min..max.
    Returns (7,) ``(x, y, z, l, w, h, yaw)`` with ``l >= w`` and yaw in [-pi/2, pi/2).
    """
    p = np.asarray(points, dtype=np.float64)[:, :3]
    z0, z1 = p[:, 2].min(), p[:, 2].max()
    xy = p[:, :2]
    if method == "pca":
        d = xy - xy.mean(0)
        cov = d.T @ d / max(len(d), 1)
        evals, evecs = np.linalg.eigh(cov)
        angles = np.array([np.arctan2(evecs[1, 1], evecs[0, 1])])
    elif method == "min_area":
        hull = _hull_2d(xy)
        if len(hull) < 3:
            angles = np.array([0.0]) if len(hull) < 2 else np.array(
                [np.arctan2(*(hull[1] - hull[0])[::-1])])
        else:
            e = np.roll(hull, -1, axis=0) - hull
            angles = np.arctan2(e[:, 1], e[:, 0]) % (np.pi / 2)
        xy = hull if len(hull) else xy
    else:
        raise ValueError(f"unknown box fit method {method!r}")
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    u = c * xy[None, :, 0] + s * xy[None, :, 1]   # (A, n)
    v = -s * xy[None, :, 0] + c * xy[None, :, 1]
    du = u.max(1) - u.min(1)
    dv = v.max(1) - v.min(1)
    k = int(np.argmin(du * dv))
    a = angles[k]
    uc = 0.5 * (u[k].max() + u[k].min())
    vc = 0.5 * (v[k].max() + v[k].min())
    l, w = du[k], dv[k]
    if w > l:
        l, w, a = w, l, a + np.pi / 2
    cx = np.cos(angles[k]) * uc - np.sin(angles[k]) * vc
    cy = np.sin(angles[k]) * uc + np.cos(angles[k]) * vc
    yaw = float((a + np.pi / 2) % np.pi - np.pi / 2)
    return np.array([cx, cy, 0.5 * (z0 + z1), l, w, z1 - z0, yaw])
