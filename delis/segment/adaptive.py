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

The grid is coarser where the reach is longer: the points fall in bands of s (edges at 1.5, 2, 4,
8, ... below max_scale, see :func:`_bands`), and a band whose points all have s >= k takes cells k
times as wide, still cliques. Each band has its own union-find; the joins across a band's edge all lie
in a narrow strip of range around it, which gets one more. The labels, numbering included, are
those of one union-find over the finest grid (:func:`delis._native.component_labels`): on the
shared object frames the bands take about 0.8 of the time of one grid, on simulated VLP-16,
HDL-32E and OS1-64 scans (whose profiles reach up to 14, 9.5 and 5 times) 0.28, 0.40 and 0.78.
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
    edges, widths = _bands(float(radius), float(reach_range), float(max_scale))
    sides = side * np.array((1.0, *edges))
    from .._native import component_labels

    g = _Grid(xyz, scale, radius, reach_range, max_scale, np.array(edges), sides)
    roots = np.empty(n, dtype=np.int64)
    for b in range(len(sides)):
        g.union_find(b, roots)
    pa, pb = [], []
    for b, (e, w) in enumerate(zip(edges, widths)):
        lo, mid, hi = g.band_points[b:b + 3]
        if lo == mid or mid == hi:
            continue
        # the joins across edge e: every pair of them lies in the strip |t - e| < w, and in no
        # other band than the two beside the edge (bands are wider than any join)
        at = np.flatnonzero(np.abs(g.t[lo:hi] - e) < w) + lo
        if len(at) < 2 or at[0] >= mid or at[-1] < mid:
            continue
        # its points all have s > e - w: cells as wide as that are cliques
        strip = _Grid(xyz.take(g.order[at], axis=0), scale, radius, reach_range, max_scale, np.zeros(0),
                      side * np.array([max(1.0, (e - w) * (1.0 - 1e-6))]))
        sroots = np.empty(len(at), dtype=np.int64)
        # seeded with what the bands joined already: the strip's search skips those pairs
        strip.union_find(0, sroots, roots[at[strip.order]])
        join = sroots != np.arange(len(at))
        pa.append(at[strip.order[join]])
        pb.append(at[strip.order[sroots[join]]])
    out = np.empty(n, dtype=np.int64)
    cat = (lambda v: np.concatenate(v) if v else np.zeros(0, np.int64))
    component_labels(roots, cat(pa), cat(pb), g.q, g.order, 1.0 / side, float(_OFFSET), 2 * _OFFSET, out)
    return out


@functools.lru_cache(maxsize=16)
def _bands(radius: float, reach_range: float, max_scale: float) -> tuple[tuple, tuple]:
    """The edges of the reach bands, in s (ascending), and the half-width, in t = BEV range /
    reach_range, of the strip across each edge that holds every join across it.

    A band's points all have s of at least its lower edge k, so its grid's cells, of side k / sqrt(3),
    are cliques: far from the sensor, where the points are sparse and the reach long, a cell and a
    neighbour search cover k times as much. Edges at 1.5 and the powers of two below max_scale (1.5,
    2, 4, 8, ...: a band's reach is at most twice its cells' clique reach), kept where the band below
    is wider (in t) than any join reaches (max_scale * radius / reach_range), so that a join crosses
    one edge at most. A join (i, j) across edge e, t_i < e <= t_j, has a BEV length
    under s_j * radius, so t_j - t_i < s_j * rho (rho = radius / reach_range), with s_j = min(t_j,
    max_scale): both points lie within min(max_scale * rho, e * rho / (1 - rho)) of e."""
    if max_scale <= 1:
        return (), ()
    rho = radius / reach_range
    reach = max_scale * rho * (1 + 1e-6)
    edges: list[float] = []
    e = 1.5
    while e < max_scale:
        if not edges or e - edges[-1] >= reach:
            edges.append(e)
        e = 2.0 if e == 1.5 else 2.0 * e
    wide = [min(max_scale * rho, e * rho / (1 - rho) if rho < 1 else math.inf) * (1 + 1e-6) for e in edges]
    return tuple(edges), tuple(wide)


class _Grid:
    """The points of one union-find (a scan, or a strip across a band edge) sorted by band, then
    by cell (``adaptive_cells``): ``q``, ``t``, ``order`` per sorted point, the cells of each band."""

    def __init__(self, xyz, scale, radius, reach_range, max_scale, edges, sides):
        from .._native import adaptive_cells

        n = len(xyz)
        self.q, self.s, self.t = np.empty((n, 3)), np.empty(n), np.empty(n)
        keys, self.order, lohi = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(6, np.int64)
        self.starts, self.ends, self.ukeys = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
        self.cscale, self.bound = np.empty(n), np.empty(n)
        self.band_cells = np.empty(len(sides) + 1, np.int64)
        # cell indices offset by _OFFSET so that they are positive (truncation is then floor) and keys
        # never wrap: no pass for the minimum (coordinates within +-_OFFSET/2 cells, some 45 km); the
        # points sorted by band and cell key, stably, and what the union-find needs of them, in one
        # compiled call (delis.native.reference.adaptive_cells spells it out in numpy).
        # A point that can join one of a cell lies less than max_scale * radius further out (BEV), so
        # its reach is at most the cell's bound
        m = adaptive_cells(xyz, scale, 1.0 / reach_range, float(max_scale), max_scale * radius, float(reach_range),
                           edges, 1.0 / sides, float(_OFFSET), 2 * _OFFSET, self.q, self.s, self.t, keys, self.order,
                           lohi, self.starts, self.ends, self.ukeys, self.cscale, self.bound, self.band_cells)
        self.reach = [int(math.ceil(max_scale / side)) + 1 for side in sides]
        if m < 0 or lohi[:3].min() < max(self.reach) or lohi[3:].max() >= 2 * _OFFSET - max(self.reach):
            raise ValueError("coordinates too far from the origin for the adaptive graph")
        self.m, self.sides, self.max_scale = m, sides, max_scale
        self.band_points = np.append(self.starts[:m], n)[self.band_cells]

    def union_find(self, b: int, roots: np.ndarray, groups: np.ndarray | None = None) -> None:
        """Band b's union-find: roots (n,) gets, for its points, the sorted point of their root
        (``groups``: per sorted point of the band, joins known beforehand, see union_find_scaled)."""
        from .._native import union_find_scaled

        c0, c1 = self.band_cells[b], self.band_cells[b + 1]
        if c0 == c1:
            return
        p0, p1 = self.band_points[b], self.band_points[b + 1]
        offs, colmin, mind2 = _offsets(2 * _OFFSET, float(self.sides[b]), self.max_scale, self.reach[b])
        part = roots[p0:p1]
        union_find_scaled(self.q[p0:p1], self.s[p0:p1], self.cscale[c0:c1], self.bound[c0:c1], self.ukeys[c0:c1],
                          self.starts[c0:c1] - p0, self.ends[c0:c1] - p0, offs, colmin, mind2, 2 * _OFFSET, part,
                          groups)
        if p0:
            part += p0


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
