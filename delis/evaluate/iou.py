"""Box overlaps on the CPU, vectorised in numpy: image boxes, rotated bird's-eye-view boxes, 3D boxes.

Rotated rectangles are intersected exactly (no sampling, no GPU): the intersection of two convex
polygons is bounded by the pieces of each polygon's edges that lie inside the other, so its area
is, by Green's theorem, ``1/2 * sum(cross(p0, p1))`` over those pieces. Each edge is clipped
against the other rectangle's four half-planes (Cyrus-Beck), which vectorises over any number of
box pairs at once. Edges that lie on a common line are counted once when they run the same way
(the shared boundary) and cancel when they run opposite ways (boxes that only touch).

Conventions:

- image boxes: ``(x1, y1, x2, y2)`` pixels;
- BEV boxes: ``(x, y, l, w, yaw)``, centre, extent ``l`` along the heading ``yaw`` (counter-clockwise
  from +x), ``w`` across it;
- 3D boxes: ``(x, y, z, l, w, h, yaw)`` as in :mod:`delis.geometry` (centre of box, yaw about +z).

Functions named ``*_pairs`` take two arrays of the same length P and return (P,) values, one per
row pair; the others take (N, .) and (M, .) and return the (N, M) matrix.
"""

from __future__ import annotations

import numpy as np

# sin(angle) below which two edges count as parallel, and distance (metres, after moving the
# pair's origin to the first box's centre) below which parallel edges count as collinear
_PARALLEL_SIN = 1e-10
_COLLINEAR_DIST = 1e-9


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def bev_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners of BEV boxes. boxes: (P, 5) ``x y l w yaw``. Returns (P, 4, 2), counter-clockwise.

    Negative extents (KITTI's -1 placeholders) are taken by absolute value so the order stays
    counter-clockwise.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    l, w = np.abs(b[:, 2:3]), np.abs(b[:, 3:4])
    sx = np.array([0.5, -0.5, -0.5, 0.5])
    sy = np.array([0.5, 0.5, -0.5, -0.5])
    lx, ly = l * sx, w * sy  # (P, 4)
    c, s = np.cos(b[:, 4:5]), np.sin(b[:, 4:5])
    return np.stack([b[:, 0:1] + c * lx - s * ly, b[:, 1:2] + s * lx + c * ly], axis=-1)


def _clipped_edge_area(X: np.ndarray, Y: np.ndarray, x_is_second: bool) -> np.ndarray:
    """Green's-theorem contribution of the edges of polygons X that lie inside polygons Y.

    X, Y: (P, 4, 2) counter-clockwise convex quadrilaterals. Returns (P,).
    ``x_is_second`` selects the tie rule for collinear same-direction edges: the first polygon's
    edge is kept, the second's dropped, so a shared boundary counts once.
    """
    p = X[:, :, None, :]                                   # (P, 4, 1, 2) edge starts
    d = (np.roll(X, -1, axis=1) - X)[:, :, None, :]        # (P, 4, 1, 2) edge vectors
    yk = Y[:, None, :, :]                                   # (P, 1, 4, 2) half-plane anchors
    ek = (np.roll(Y, -1, axis=1) - Y)[:, None, :, :]        # (P, 1, 4, 2) half-plane directions
    num = _cross(ek, p - yk)                                # f(t) = num + t * den >= 0 inside
    den = _cross(ek, d)
    len_e = np.hypot(ek[..., 0], ek[..., 1])
    len_d = np.hypot(d[..., 0], d[..., 1])
    scale = np.maximum(len_e * len_d, 1e-300)
    parallel = np.abs(den) <= _PARALLEL_SIN * scale
    dist = num / np.maximum(len_e, 1e-300)                  # signed distance of the edge start
    if x_is_second:
        same_dir = (ek[..., 0] * d[..., 0] + ek[..., 1] * d[..., 1]) > 0
        par_inside = np.where(same_dir, dist > _COLLINEAR_DIST, dist >= -_COLLINEAR_DIST)
    else:
        par_inside = dist >= -_COLLINEAR_DIST
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -num / den
    lo = np.where(~parallel & (den > 0), t, 0.0).max(axis=2)       # (P, 4)
    hi = np.where(~parallel & (den < 0), t, 1.0).min(axis=2)
    lo = np.maximum(lo, 0.0)
    hi = np.minimum(hi, 1.0)
    keep = (par_inside | ~parallel).all(axis=2) & (hi > lo)
    p, d = p[:, :, 0, :], d[:, :, 0, :]
    p0 = p + lo[..., None] * d
    p1 = p + hi[..., None] * d
    return np.where(keep, 0.5 * _cross(p0, p1), 0.0).sum(axis=1)


def _bev_pair_arrays(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Two arrays of BEV boxes as (P, 5) float64, checked to be pairs (the same length)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    if len(a) != len(b):
        raise ValueError(f"pair arrays differ in length: {len(a)} and {len(b)}")
    return a, b


def bev_intersection_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection area of BEV box pairs. a, b: (P, 5) ``x y l w yaw``. Returns (P,) m^2."""
    a, b = _bev_pair_arrays(a, b)
    if len(a) == 0:
        return np.zeros(0)
    origin = a[:, None, :2]
    A = bev_corners(a) - origin
    B = bev_corners(b) - origin
    inter = _clipped_edge_area(A, B, False) + _clipped_edge_area(B, A, True)
    return np.clip(inter, 0.0, None)


def bev_iou_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """IoU of BEV box pairs (P, 5) -> (P,). criterion -1: over the union, 0: over a's area, 1: over b's."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    inter = bev_intersection_pairs(a, b)
    area_a = np.abs(a[:, 2] * a[:, 3])
    area_b = np.abs(b[:, 2] * b[:, 3])
    denom = {-1: area_a + area_b - inter, 0: area_a, 1: area_b}[criterion]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denom > 0, inter / denom, 0.0)


def iou3d_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """IoU of 3D box pairs. a, b: (P, 7) ``x y z l w h yaw`` (centre). Returns (P,).

    The volume overlap is the BEV intersection area times the overlap of the vertical extents.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 7)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 7)
    inter_area = bev_intersection_pairs(a[:, [0, 1, 3, 4, 6]], b[:, [0, 1, 3, 4, 6]])
    ha, hb = np.abs(a[:, 5]), np.abs(b[:, 5])
    top = np.minimum(a[:, 2] + ha / 2, b[:, 2] + hb / 2)
    bottom = np.maximum(a[:, 2] - ha / 2, b[:, 2] - hb / 2)
    inter = inter_area * np.maximum(top - bottom, 0.0)
    vol_a = np.abs(a[:, 3] * a[:, 4]) * ha
    vol_b = np.abs(b[:, 3] * b[:, 4]) * hb
    denom = {-1: vol_a + vol_b - inter, 0: vol_a, 1: vol_b}[criterion]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(denom > 0, inter / denom, 0.0)


def image_iou_pairs(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """Overlap of image box pairs (P, 4) ``x1 y1 x2 y2`` -> (P,), as the KITTI devkit computes it.

    criterion -1: intersection over union; 0: over a's area; 1: over b's area.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    w = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    h = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    ok = (w > 0) & (h > 0)
    inter = np.where(ok, w * h, 0.0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    denom = {-1: area_a + area_b - inter, 0: area_a, 1: area_b}[criterion]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok & (denom != 0), inter / denom, 0.0)


def _matrix(fn, a: np.ndarray, b: np.ndarray, width: int, **kw) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(-1, width)
    b = np.asarray(b, dtype=np.float64).reshape(-1, width)
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        return np.zeros((n, m))
    ia, ib = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    return fn(a[ia], b[ib], **kw).reshape(n, m)


def image_iou(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """(N, 4) x (M, 4) image boxes -> (N, M) overlap (see :func:`image_iou_pairs`)."""
    return _matrix(image_iou_pairs, a, b, 4, criterion=criterion)


def bev_iou(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """(N, 5) x (M, 5) BEV boxes ``x y l w yaw`` -> (N, M) rotated IoU."""
    return _matrix(bev_iou_pairs, a, b, 5, criterion=criterion)


def iou3d(a: np.ndarray, b: np.ndarray, criterion: int = -1) -> np.ndarray:
    """(N, 7) x (M, 7) 3D boxes ``x y z l w h yaw`` -> (N, M) 3D IoU."""
    return _matrix(iou3d_pairs, a, b, 7, criterion=criterion)


def velo_bev(boxes: np.ndarray) -> np.ndarray:
    """(M, 7) Velodyne boxes -> (M, 5) BEV boxes ``x y l w yaw``."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 7)[:, [0, 1, 3, 4, 6]]


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a``-``b``, all (..., 2), broadcast."""
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def bev_gap_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The gap between BEV box pairs, metres: the shortest distance between the two rectangles, 0 where
    they touch or overlap. a, b: (P, 5) ``x y l w yaw``. Returns (P,)."""
    a, b = _bev_pair_arrays(a, b)
    if len(a) == 0:
        return np.zeros(0)
    A, B = bev_corners(a), bev_corners(b)   # (P, 4, 2)

    def corner_to_edges(X, Y):   # (P,): the nearest of X's corners to Y's edges
        p = X[:, :, None, :]
        return _point_segment_distance(p, Y[:, None, :, :], np.roll(Y, -1, axis=1)[:, None, :, :]).min(axis=(1, 2))

    def contains(X, Y):   # (P,): some corner of Y inside rectangle X (counter-clockwise corners)
        edges = np.roll(X, -1, axis=1) - X
        rel = Y[:, :, None, :] - X[:, None, :, :]
        return (_cross(edges[:, None, :, :], rel) >= 0).all(axis=2).any(axis=1)

    gap = np.minimum(corner_to_edges(A, B), corner_to_edges(B, A))
    overlap = (bev_intersection_pairs(a, b) > 0) | contains(A, B) | contains(B, A)
    return np.where(overlap, 0.0, gap)


def nearest_gaps(boxes: np.ndarray) -> np.ndarray:
    """(K,) each BEV box's gap (:func:`bev_gap_pairs`) to the nearest other box of ``boxes`` (K, 5);
    ``inf`` where it is alone."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    K = len(b)
    out = np.full(K, np.inf)
    if K < 2:
        return out
    i, j = np.triu_indices(K, 1)
    g = bev_gap_pairs(b[i], b[j])
    np.minimum.at(out, i, g)
    np.minimum.at(out, j, g)
    return out
