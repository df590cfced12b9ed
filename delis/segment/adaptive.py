"""The adaptive radius graph: a neighbourhood that is taller than it is wide and grows with range.

A spinning LiDAR samples a surface ever more sparsely with range: its rings are a fixed angle
apart, so at 30 m a car's side is hit every 0.2-0.3 m in height, and its windows, which return
nothing, leave a gap of 0.4-0.8 m between the body and the roof ring. A fixed r = 0.35 m cuts such a
car into pieces stacked in z and along the beam. Here two points i and j join when

    (dx^2 + dy^2) / rxy^2 + dz^2 / rz^2 < max(s_i, s_j)^2,    s = clip(range / reach_range, 1, max_scale)

with ``rxy`` = ``radius`` and ``rz`` = ``z_radius``: up to ``reach_range`` metres (BEV range of the
point) the neighbourhood is a fixed ellipsoid, beyond it both semi-axes grow in proportion to
range, up to ``max_scale`` times. Near the sensor, where objects stand close together (a row of
parked cars 0.6 m apart), the horizontal reach stays short. The clusters are the connected
components, as in the radius graph; with ``z_radius == radius`` and ``max_scale == 1`` they are
exactly the radius graph's.

Two backends give the same partition: ``grid`` (default; a compiled union-find over cells that
are cliques at the smallest reach, like :mod:`delis.segment.radius_graph`, which skips cell pairs
out of reach and cells already joined) and ``kdtree`` (scipy cKDTree pairs within the
largest reach, then the per-pair test, then connected components: the reference). In the grid,
every cell searches forward only as far as the largest reach a point joining it can have: near
the sensor that is the radius graph's few columns, and only the far cells search wider.
"""

from __future__ import annotations

import functools
import math

import numpy as np


_OFFSET = 1 << 18  # cell index offset (2 * _OFFSET cells per axis; keys below 2**57)


def reach_scale(xyz: np.ndarray, reach_range: float, max_scale: float) -> np.ndarray:
    """(N, 3) -> (N,) float64 s = clip(BEV range / reach_range, 1, max_scale)."""
    rho = np.hypot(xyz[:, 0], xyz[:, 1])
    return np.clip(rho / reach_range, 1.0, max_scale)


def adaptive_labels(xyz: np.ndarray, radius: float, z_radius: float, reach_range: float, max_scale: float,
                    backend: str = "grid") -> np.ndarray:
    """(N, 3) float64 -> (N,) int64 component id per point (0..C-1); see the module docstring."""
    if radius <= 0 or z_radius <= 0 or reach_range <= 0:
        raise ValueError("radius, z_radius and reach_range must be positive")
    if max_scale < 1:
        raise ValueError("max_scale must be at least 1")
    n = len(xyz)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    xyz = np.ascontiguousarray(xyz[:, :3], dtype=np.float64)
    scale = 1.0 / np.array([radius, radius, z_radius])
    if backend == "kdtree":
        q = np.ascontiguousarray(xyz[:, :3] * scale, dtype=np.float64)
        rho = np.sqrt(xyz[:, 0] * xyz[:, 0] + xyz[:, 1] * xyz[:, 1])
        return _kdtree_components(q, np.clip(rho * (1.0 / reach_range), 1.0, max_scale), max_scale)
    if backend != "grid":
        raise ValueError(f"unknown backend {backend!r} (expected grid or kdtree)")
    side = 1.0 / math.sqrt(3.0) * (1.0 - 1e-9)
    reach_cells = int(math.ceil(max_scale / side)) + 1
    # cell indices offset by _OFFSET so that they are positive (truncation is then floor) and keys
    # never wrap: no pass for the minimum (coordinates within +-_OFFSET/2 cells, some 45 km); the
    # points sorted by cell key, stably, and what the union-find needs of them, in one compiled
    # call (delis.native.reference.adaptive_cells spells it out in numpy)
    from .._native import adaptive_cells, union_find_scaled

    qo, ss = np.empty((n, 3)), np.empty(n)
    skey, order, lohi = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(6, np.int64)
    starts, ends, ukeys = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    cscale, bound = np.empty(n), np.empty(n)
    # a point that can join one of a cell lies less than max_scale * radius further out (BEV), so
    # its reach is at most the cell's bound
    m = adaptive_cells(xyz, scale, 1.0 / reach_range, float(max_scale), max_scale * radius, float(reach_range),
                       1.0 / side, float(_OFFSET), 2 * _OFFSET, qo, ss, skey, order, lohi, starts, ends, ukeys,
                       cscale, bound)
    if m < 0 or lohi[:3].min() < reach_cells or lohi[3:].max() >= 2 * _OFFSET - reach_cells:
        raise ValueError("coordinates too far from the origin for the adaptive graph")
    offs, colmin, mind2 = _offsets(2 * _OFFSET, side, max_scale, reach_cells)
    roots = np.empty(n, dtype=np.int64)
    union_find_scaled(qo, ss, cscale[:m], bound[:m], ukeys[:m], starts[:m], ends[:m], offs, colmin, mind2,
                      2 * _OFFSET, roots)
    is_root = roots == np.arange(n)
    comp = (np.cumsum(is_root) - 1)[roots]
    out = np.empty(n, dtype=np.int64)
    out[order] = comp
    return out


def _kdtree_components(q: np.ndarray, s: np.ndarray, max_scale: float) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(q)
    pairs = cKDTree(q).query_pairs(max_scale, output_type="ndarray")
    d2 = ((q[pairs[:, 0]] - q[pairs[:, 1]]) ** 2).sum(1)
    sp = np.maximum(s[pairs[:, 0]], s[pairs[:, 1]])
    pairs = pairs[d2 < sp * sp]
    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


@functools.lru_cache(maxsize=16)
def _offsets(dim: int, side: float, max_scale: float, reach: int):
    """Forward neighbour columns ``(key offset of (dx, dy, 0), dz_min, dz_max)`` (cells after the
    centre one in key order) that can hold a point within ``max_scale`` of one in the centre cell,
    sorted by the smallest
    squared horizontal distance to the column (returned too), and the table (columns, 2*reach+1)
    of the smallest squared distance to the cell (dx, dy, dz) (inf where out of reach); for
    cell keys ``(cx * dim + cy) * dim + cz``. The same for every scan (cached, read-only)."""
    d = np.arange(-reach, reach + 1)
    dx, dy, dz = np.meshgrid(d, d, d, indexing="ij")
    gap = np.maximum(np.abs(np.stack([dx, dy, dz])) - 1, 0)
    d2 = side * side * (gap ** 2).sum(0)
    col = (dx * dim + dy) * dim
    ok = (d2 < max_scale * max_scale) & (col + dz > 0)
    d2 = np.where(ok, d2, np.inf)
    has = ok.any(2)
    w = 2 * reach + 1
    cols = col[:, :, 0][has]
    colmin = (side * side * (gap[0] ** 2 + gap[1] ** 2))[:, :, 0][has]
    dz_min = np.where(ok, dz, np.iinfo(np.int64).max).min(2)[has]
    dz_max = np.where(ok, dz, np.iinfo(np.int64).min).max(2)[has]
    table = d2[has].reshape(-1, w)
    o = np.lexsort((cols, colmin))
    offs = np.ascontiguousarray(np.stack([cols[o], dz_min[o], dz_max[o]], 1).astype(np.int64))
    out = offs, np.ascontiguousarray(colmin[o], dtype=np.float64), np.ascontiguousarray(table[o])
    for a in out:
        a.setflags(write=False)
    return out


def absorb_fragments(xyz: np.ndarray, labels: np.ndarray, radius: float, z_radius: float, reach_range: float,
                     max_scale: float, small: int, reach: float) -> np.ndarray:
    """Join every cluster of fewer than ``small`` points to the cluster nearest to it, when that
    one lies within ``reach`` times its points' own reach (the ellipsoid metric of
    :func:`adaptive_labels`). At range an object often comes as one piece and a few splinters
    (a mirror, a wheel arch, two points of the roof): the splinters would be dropped by the size
    filter and cost the object its IoU.

    Exactly: a point i of a small cluster and a point j of another cluster are partners when
    ``|q_i - q_j| < reach * max(s_i, s_j)`` (q: x / radius, y / radius, z / z_radius; s the reach
    scale of :func:`reach_scale`); the small cluster links to the cluster of its nearest partner
    over all its points (ties: the lower point index). Each small cluster links to one cluster only,
    so a chain of links never joins two clusters of ``small`` or more points: every joined group
    holds at most one of them. Joined groups are numbered by their lowest old id, in order.
    (N,) int64 labels 0..C-1 in, (N,) int64 labels out (0..C'-1). Compiled (``delis._native``): a
    BEV grid over all points, searched from each small cluster's points as far as a partner can lie.
    """
    n = len(xyz)
    if n == 0 or small <= 1 or reach <= 0:
        return labels
    from .._native import absorb_fragments as _absorb

    lab = np.ascontiguousarray(labels, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    _absorb(np.ascontiguousarray(xyz[:, :3], dtype=np.float64), lab, int(lab.max()) + 1, float(radius),
            float(z_radius), float(reach_range), float(max_scale), int(small), float(reach), out)
    return out
