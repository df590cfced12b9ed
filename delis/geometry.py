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
    Hull and calipers run in one compiled pass over all clusters (numba).
    """
    p = np.asarray(points)[:, :3]
    labels = np.asarray(labels)
    sel = np.flatnonzero((labels >= 0) & (labels < k))
    # sorted by cluster, then x, then y: what the monotone-chain hull needs
    order = sel[np.lexsort((p[sel, 1], p[sel, 0], labels[sel]))]
    lab = labels[order]
    starts = np.searchsorted(lab, np.arange(k + 1))
    return _box_kernel()(np.ascontiguousarray(p[order], dtype=np.float64), starts)


_BOX_KERNEL = None


def _box_kernel():
    global _BOX_KERNEL
    if _BOX_KERNEL is not None:
        return _BOX_KERNEL
    import numba

    @numba.njit(cache=True)
    def cross(ox, oy, ax, ay, bx, by):
        return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)

    @numba.njit(cache=True)
    def boxes(p, starts):
        k = starts.shape[0] - 1
        out = np.zeros((k, 7))
        hull = np.empty((p.shape[0] * 2 + 2, 2))
        for c in range(k):
            s, e = starts[c], starts[c + 1]
            n = e - s
            if n == 0:
                continue
            z0, z1 = p[s, 2], p[s, 2]
            for i in range(s, e):
                z0 = min(z0, p[i, 2])
                z1 = max(z1, p[i, 2])
            # Andrew's monotone chain over points sorted by x then y
            h = 0
            for i in range(s, e):
                while h >= 2 and cross(hull[h - 2, 0], hull[h - 2, 1], hull[h - 1, 0], hull[h - 1, 1],
                                       p[i, 0], p[i, 1]) <= 0:
                    h -= 1
                hull[h, 0], hull[h, 1] = p[i, 0], p[i, 1]
                h += 1
            lo = h + 1
            for i in range(e - 2, s - 1, -1):
                while h >= lo and cross(hull[h - 2, 0], hull[h - 2, 1], hull[h - 1, 0], hull[h - 1, 1],
                                        p[i, 0], p[i, 1]) <= 0:
                    h -= 1
                hull[h, 0], hull[h, 1] = p[i, 0], p[i, 1]
                h += 1
            if h > 1:
                h -= 1  # the last point repeats the first
            best = np.inf
            ba, bu0, bu1, bv0, bv1 = 0.0, 0.0, 0.0, 0.0, 0.0
            for j in range(h):
                dx = hull[(j + 1) % h, 0] - hull[j, 0]
                dy = hull[(j + 1) % h, 1] - hull[j, 1]
                if dx == 0.0 and dy == 0.0 and h > 1:
                    continue
                a = np.arctan2(dy, dx) if h > 1 else 0.0
                ca, sa = np.cos(a), np.sin(a)
                u0, u1, v0, v1 = np.inf, -np.inf, np.inf, -np.inf
                for m in range(h):
                    u = ca * hull[m, 0] + sa * hull[m, 1]
                    v = -sa * hull[m, 0] + ca * hull[m, 1]
                    u0, u1, v0, v1 = min(u0, u), max(u1, u), min(v0, v), max(v1, v)
                area = (u1 - u0) * (v1 - v0)
                # ties (collinear clusters have zero area): take the longer rectangle
                if area < best - 1e-12 or (abs(area - best) <= 1e-12 and (u1 - u0) > (bu1 - bu0)):
                    best, ba, bu0, bu1, bv0, bv1 = area, a, u0, u1, v0, v1
            l, w, a = bu1 - bu0, bv1 - bv0, ba
            uc, vc = 0.5 * (bu0 + bu1), 0.5 * (bv0 + bv1)
            ca, sa = np.cos(ba), np.sin(ba)
            if w > l:
                l, w, a = w, l, a + np.pi / 2
            out[c, 0] = ca * uc - sa * vc
            out[c, 1] = sa * uc + ca * vc
            out[c, 2] = 0.5 * (z0 + z1)
            out[c, 3], out[c, 4], out[c, 5] = l, w, z1 - z0
            out[c, 6] = (a + np.pi / 2) % np.pi - np.pi / 2
        return out

    _BOX_KERNEL = boxes
    return boxes


#: Typical KITTI box sizes (l, w, h) in metres, the means of the KITTI training labels.
CLASS_SIZE_PRIORS = {"Car": (3.88, 1.63, 1.53), "Pedestrian": (0.84, 0.66, 1.76), "Cyclist": (1.76, 0.60, 1.74)}


def complete_boxes(boxes: np.ndarray, classes, priors: dict = CLASS_SIZE_PRIORS) -> np.ndarray:
    """Grow fitted boxes to at least their class's typical size, away from the sensor.

    A LiDAR sees the near faces of an object only, so a box fitted to its points is short on the
    far side, and ground removal takes the bottom few centimetres. For each box whose class has a
    prior (l, w, h), a side shorter than the prior is lengthened to it, keeping the face nearest
    the sensor where it is (the far face moves); a box lower than the prior is extended
    downwards. Boxes already as large as the prior, and classes without one (Misc), are kept.

    boxes: (K, 7) ``x y z l w h yaw``; classes: K class names. Returns a new (K, 7) array.
    """
    out = np.array(boxes, dtype=np.float64, copy=True).reshape(-1, 7)
    for k, cls in enumerate(classes):
        prior = priors.get(str(cls))
        if prior is None:
            continue
        x, y, z, l, w, h, yaw = out[k]
        c, s = np.cos(yaw), np.sin(yaw)
        axes = (np.array([c, s]), np.array([-s, c]))
        centre = np.array([x, y])
        dims = [l, w]
        for i, (axis, want) in enumerate(zip(axes, prior[:2])):
            grow = want - dims[i]
            if grow <= 0:
                continue
            # the sensor is at the origin: move the centre along the axis, away from it
            away = -np.sign(np.dot(-centre, axis)) or 1.0
            centre = centre + axis * away * grow / 2
            dims[i] = want
        if h < prior[2]:
            z -= (prior[2] - h) / 2
            h = prior[2]
        out[k] = [centre[0], centre[1], z, dims[0], dims[1], h, yaw]
    return out
