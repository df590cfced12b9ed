"""Context features of clusters: what the scan around a cluster says that its points alone do not.

A cluster cut out of a scan loses its surroundings: whether it is half hidden behind something
nearer, whether it stands on the ground or floats above it, and how many beams it spans. These
are what tell a car seen from one corner behind another car from a bush. :func:`context_features`
computes them for every cluster of a scan, arrays in, arrays out (numpy, a few milliseconds per
scan):

==  ======================  ================================================================
0   ``has_context``         1 for a cluster cut from a scan, 0 for a pre-cut cluster without a
                            scan (every other feature is then 0: :func:`missing_context`)
1   ``occluded``            share of the cluster's rings (beam rows) that touch, within
                            ``window`` columns or one row, a point of something else at least
                            ``margin`` m nearer to the sensor: 0 = free, 1 = hidden on every ring
2   ``bottom_above_ground`` lowest point of the cluster above the local ground (the mean height
                            of the ground points within ``ground_window`` m of its centroid;
                            -1.73 m, the KITTI sensor height, where there are none), metres
3   ``rings``               number of beam rows the cluster spans (elevation bins of
                            ``row_deg``)
4   ``azimuth_span``        its width seen from the sensor, degrees
5   ``range``               BEV distance of its centroid, metres
6   ``log_points``          log(1 + number of its points in the scan)
==  ======================  ================================================================

The beams are modelled as a range image: ``azimuth_bins`` columns over 360 degrees and rows of
``row_deg`` in elevation (the HDL-64E's rows are about 0.4 degrees apart). Each cell keeps its
nearest non-ground point and that point's cluster; a ring of a cluster is occluded when a cell
next to one of its points holds a point of another cluster (or of none) nearer by ``margin``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .angles import azimuth_bins, elevation_rows
from .geometry import float32_rows, xyz_rows

CONTEXT_NAMES: tuple[str, ...] = ("has_context", "occluded", "bottom_above_ground", "rings", "azimuth_span",
                                  "range", "log_points")
N_CONTEXT = len(CONTEXT_NAMES)
#: fixed scale of each feature to roughly unit range (the network multiplies by it)
CONTEXT_SCALE: tuple[float, ...] = (1.0, 1.0, 1.0, 0.05, 0.05, 1 / 30, 0.2)
SENSOR_HEIGHT = 1.73


@dataclass(frozen=True)
class ContextConfig:
    """Options of :func:`context_features`.

    azimuth_bins: columns of the range image over 360 degrees (2048: 0.18 degrees).
    row_deg: elevation of one row, degrees; min_elev_deg: elevation of row 0.
    window: columns each side of a point searched for a nearer occluder.
    margin: an occluder is at least this much nearer than the point, metres.
    ground_cell: cell of the ground-height grid, metres; ground_window: half-size of the square
        around the centroid whose ground points give the local ground height, metres.
    """

    azimuth_bins: int = 2048
    row_deg: float = 0.4
    min_elev_deg: float = -26.0
    n_rows: int = 90
    window: int = 4
    margin: float = 0.5
    ground_cell: float = 1.0
    ground_window: float = 3.0


def missing_context(n: int) -> np.ndarray:
    """(n, N_CONTEXT) float32 zeros: the context of clusters that come without a scan."""
    return np.zeros((n, N_CONTEXT), np.float32)


def context_features(points: np.ndarray, labels: np.ndarray, ground: np.ndarray | None = None,
                     cfg: ContextConfig = ContextConfig(), n_clusters: int | None = None) -> np.ndarray:
    """Context of every cluster of one scan -> (K, N_CONTEXT) float32 (columns: CONTEXT_NAMES).

    points: (N, >=3) the scan, Velodyne frame; labels: (N,) int cluster id per point, -1 none;
    ground: (N,) bool, True for ground points (None: no point is ground); points with a
    non-finite coordinate are ignored. n_clusters: K (default labels.max() + 1); a cluster
    without points gets has_context 1 and zeros.
    """
    pts = np.asarray(points)
    labels = np.asarray(labels, dtype=np.int64)
    K = int(labels.max()) + 1 if n_clusters is None and len(labels) and labels.max() >= 0 else int(n_clusters or 0)
    out = np.zeros((K, N_CONTEXT), np.float32)
    if K == 0:
        return out
    out[:, 0] = 1.0
    g = np.zeros(len(pts), bool) if ground is None else np.asarray(ground, bool)
    # --- range image of the non-ground points: nearest point and its cluster per cell
    W, H = cfg.azimuth_bins, cfg.n_rows
    idx, x, y, z, rb, ri, lab = _range_points(pts, g, labels)
    sums, rings, azimuth, elevation = _kernels()
    # numpy's float32 arctan2 bins, compiled (delis/angles.py: the formulas are there)
    col = azimuth(x, y, W)
    row = elevation(z, rb, cfg.min_elev_deg, cfg.row_deg, H)
    # a cell holds about one return; where it holds more, the one written last stands for it
    # (the same one in both images); and per cluster its points, x and y sums and lowest z
    img, lab_img, cnt, sx, sy, zmin = sums(lab, ri, row * W + col, x, y, z, K, H * W)
    cx = sx / np.maximum(cnt, 1)
    cy = sy / np.maximum(cnt, 1)
    # --- rings: (cluster, row) pairs of its non-ground points; a ring is occluded when a cell
    # beyond either end (within ``window`` columns, one row up or down) holds something else
    # nearer than the ring's nearest point by ``margin``
    ccent = ((np.arctan2(cy, cx) + np.pi) * (W / (2 * np.pi))).astype(np.int64) % W
    n_rings, n_occ, cmin, cmax = rings(lab, ri, col, row, ccent, img, lab_img, W, cfg.window, cfg.margin)
    out[:, 1] = np.where(n_rings > 0, n_occ / np.maximum(n_rings, 1), 0.0)
    out[:, 3] = n_rings
    out[:, 5] = np.hypot(cx, cy)
    out[:, 6] = np.log1p(cnt)
    # azimuth span: the columns its rings cover, relative to its centroid's column (no wrap problem)
    out[:, 4] = np.where(cmax >= cmin, (cmax - cmin + 1) * (360.0 / W), 0.0)
    # --- local ground height around each centroid
    gz = _local_ground(*_ground_points(pts, g), cx, cy, cfg)
    out[:, 2] = np.where(cnt > 0, zmin - gz, 0.0)
    return out


def _range_points(pts: np.ndarray, g: np.ndarray, labels: np.ndarray):
    """The range image's points: (idx, x, y, z, rb, ri, lab) of the points not ground whose
    coordinates are finite and that lie over 0.5 m from the sensor; rb, ri their distances in BEV
    and in 3D (float32), lab (int64) their clusters. Compiled in one pass for float32 points
    (``delis._native.context_points``); :func:`_range_points_numpy` is its definition."""
    if not float32_rows(pts):
        return _range_points_numpy(pts, g, labels)
    from ._native import context_points

    n = len(pts)
    idx, lab = np.empty(n, np.int64), np.empty(n, np.int64)
    f = np.empty((5, n), np.float32)
    m = context_points(pts, np.ascontiguousarray(g).view(np.uint8), np.ascontiguousarray(labels, dtype=np.int64),
                       idx, *f, lab)
    return (idx[:m], *f[:, :m], lab[:m])


def _range_points_numpy(pts: np.ndarray, g: np.ndarray, labels: np.ndarray):
    """:func:`_range_points` in numpy."""
    idx = np.flatnonzero(~g)
    q = xyz_rows(pts, idx, np.float32)
    ok = np.isfinite(q[:, 0] + q[:, 1] + q[:, 2])
    if not ok.all():
        idx, q = idx[ok], q[ok]
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    rb2 = x * x + y * y
    rb = np.sqrt(rb2)
    ri = np.sqrt(rb2 + z * z)
    near = ri > 0.5
    if not near.all():
        idx, x, y, z, rb, ri = idx[near], x[near], y[near], z[near], rb[near], ri[near]
    return idx, x, y, z, rb, ri, labels[idx]


def _ground_points(pts: np.ndarray, g: np.ndarray):
    """(x, y, z) float32 of every 4th ground point (plenty for a mean height) whose coordinates
    are finite; compiled for float32 points (``delis._native.ground_sample``), else
    :func:`_ground_points_numpy`, its definition."""
    if not float32_rows(pts):
        return _ground_points_numpy(pts, g)
    from ._native import ground_sample

    f = np.empty((3, len(pts) // 4 + 1), np.float32)
    m = ground_sample(pts, np.ascontiguousarray(g).view(np.uint8), 4, *f)
    return tuple(f[:, :m])


def _ground_points_numpy(pts: np.ndarray, g: np.ndarray):
    """:func:`_ground_points` in numpy."""
    gp = xyz_rows(pts, np.flatnonzero(g)[::4], np.float32)
    gp = gp[np.isfinite(gp[:, 0] + gp[:, 1] + gp[:, 2])]
    return gp[:, 0], gp[:, 1], gp[:, 2]


def _native_sums(lab, ri, cell, x, y, z, k: int, hw: int):
    """The range image (img, lab_img) and per-cluster (cnt, sx, sy, zmin) of
    :func:`delis.native.reference.context_sums`, compiled (``delis._native.context_sums``)."""
    from ._native import context_sums

    img = np.full(hw, np.inf, np.float32)
    lab_img = np.full(hw, -2, np.int64)
    cnt, sx, sy = np.zeros(k), np.zeros(k), np.zeros(k)
    zmin = np.full(k, np.inf, np.float32)
    f32 = [np.ascontiguousarray(a, dtype=np.float32) for a in (ri, x, y, z)]
    context_sums(np.ascontiguousarray(lab, dtype=np.int64), f32[0], np.ascontiguousarray(cell, dtype=np.int64),
                 *f32[1:], img, lab_img, cnt, sx, sy, zmin)
    return img, lab_img, cnt, sx, sy, zmin


def _native_rings(lab, ri, col, row, ccent, img, lab_img, w: int, window: int, margin: float):
    """Per cluster (n_rings, n_occ, cmin, cmax) of :func:`delis.native.reference.context_rings`,
    compiled (``delis._native.context_rings``)."""
    from ._native import context_rings

    k = len(ccent)
    n_rings, n_occ = np.empty(k, np.int64), np.empty(k)
    cmin, cmax = np.empty(k, np.int64), np.empty(k, np.int64)
    i64 = [np.ascontiguousarray(a, dtype=np.int64) for a in (lab, col, row, ccent)]
    context_rings(i64[0], np.ascontiguousarray(ri, dtype=np.float32), *i64[1:], img, lab_img, int(w), int(window),
                  float(margin), n_rings, n_occ, cmin, cmax)
    return n_rings, n_occ, cmin, cmax


def _kernels():
    """The (sums, rings, azimuth bins, elevation rows) steps :func:`context_features` calls:
    compiled; the tests swap in the numpy references of :mod:`delis.native.reference` to hold the
    two to the same result."""
    return _native_sums, _native_rings, azimuth_bins, elevation_rows


def _local_ground(gx, gy, gzv, cx, cy, cfg: ContextConfig) -> np.ndarray:
    """Mean ground height within ``ground_window`` of each (cx, cy); -SENSOR_HEIGHT where none."""
    K = len(cx)
    res = np.full(K, -SENSOR_HEIGHT)
    if len(gx) == 0 or K == 0:
        return res
    s = cfg.ground_cell
    x0, y0 = min(gx.min(), cx.min()) - s, min(gy.min(), cy.min()) - s
    span = max(max(gx.max(), cx.max()) - x0, max(gy.max(), cy.max()) - y0)
    if not span <= 4000 * s:
        # points far beyond any sensor's reach (pipeline.MAX_REACH drops them; a caller may not):
        # only the ground near the centroids counts, so the grid is sized by the clusters
        m = cfg.ground_window + 2 * s
        near = ((gx >= cx.min() - m) & (gx <= cx.max() + m) & (gy >= cy.min() - m) & (gy <= cy.max() + m))
        if not near.any() or not (np.ptp(cx) <= 2000 * s and np.ptp(cy) <= 2000 * s):
            return res
        return _local_ground(gx[near], gy[near], gzv[near], cx, cy, cfg)
    nx = int((max(gx.max(), cx.max()) - x0) / s) + 2
    ny = int((max(gy.max(), cy.max()) - y0) / s) + 2
    ix = ((gx - x0) / s).astype(np.int64)
    iy = ((gy - y0) / s).astype(np.int64)
    flat = ix * ny + iy
    w = max(1, int(round(cfg.ground_window / s)))
    kx = np.clip(((cx - x0) / s).astype(np.int64), 0, nx - 1)
    ky = np.clip(((cy - y0) / s).astype(np.int64), 0, ny - 1)
    a0, a1 = np.clip(kx - w, 0, nx), np.clip(kx + w + 1, 0, nx)
    b0, b1 = np.clip(ky - w, 0, ny), np.clip(ky + w + 1, 0, ny)
    # the points and heights in each window, by summed-area tables (window_sums_numpy spells them out)
    n, t = _window_sums(flat, gzv, nx, ny, a0, a1, b0, b1)
    ok = n > 0
    res[ok] = t[ok] / n[ok]
    return res


def _window_sums(flat, gzv, nx: int, ny: int, a0, a1, b0, b1):
    """:func:`window_sums_numpy`, compiled (``delis._native.window_sums``): the same bits."""
    from ._native import window_sums

    n, t = np.empty(len(a0)), np.empty(len(a0))
    i64 = [np.ascontiguousarray(a, dtype=np.int64) for a in (flat, a0, a1, b0, b1)]
    window_sums(i64[0], np.ascontiguousarray(gzv, dtype=np.float32), int(nx), int(ny), *i64[1:], n, t)
    return n, t


def window_sums_numpy(flat, gzv, nx: int, ny: int, a0, a1, b0, b1):
    """(n, t): the points and the sum of their heights gzv in each window [a0, a1) x [b0, b1) of the
    nx x ny grid, flat the points' cells: summed-area tables of the cells' counts and sums."""
    cnt = np.bincount(flat, minlength=nx * ny).reshape(nx, ny).astype(np.float64)
    sm = np.bincount(flat, weights=gzv, minlength=nx * ny).reshape(nx, ny)
    C = np.pad(cnt.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    S = np.pad(sm.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    return C[a1, b1] - C[a0, b1] - C[a1, b0] + C[a0, b0], S[a1, b1] - S[a0, b1] - S[a1, b0] + S[a0, b0]
